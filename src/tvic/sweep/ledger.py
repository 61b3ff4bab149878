r"""The sweep ledger: one SQLite row per finished run, committed as the run finishes.

The database (``ledger.sqlite`` in the sweep's folder, WAL journal) holds three tables:

- ``meta(name, value)``: the sweep's name, its file, the number of planned runs;
- ``plan(key, idx, point, draw, controller, params)``: every run of the sweep (so that
  :meth:`Ledger.status` knows what is missing in any state);
- ``runs(key, idx, point, draw, controller, params, seed, status, message, metrics,
  final_rho_hat, wall, worker, finished)``: one row per finished run, keyed by the SHA-256
  of its resolved scenario (:func:`tvic.sweep.spec.run_key`); ``metrics`` is the JSON of
  ``{window: metric dict}``.

A run is written once (``INSERT OR IGNORE`` on its key) and committed at once, so a stopped
sweep (Ctrl-C, a crash, a killed worker) loses no finished run; resuming runs the planned
keys that have no row. Interrupted runs are not written (they run again on resume).
"""
from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
import time
from pathlib import Path

from ..errors import MissingDependencyError, OutputError

__all__ = ["Ledger", "LEDGER_NAME"]

LEDGER_NAME = "ledger.sqlite"
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS plan (key TEXT PRIMARY KEY, idx INTEGER, point INTEGER,
    draw INTEGER, controller TEXT, params TEXT);
CREATE TABLE IF NOT EXISTS runs (key TEXT PRIMARY KEY, idx INTEGER, point INTEGER,
    draw INTEGER, controller TEXT, params TEXT, seed INTEGER, status TEXT, message TEXT,
    metrics TEXT, final_rho_hat TEXT, wall REAL, worker TEXT, finished REAL);
"""


class Ledger:
    """An open sweep ledger: one connection, whose :meth:`write` may be called from any
    thread (the sweep's workers commit their own runs; writes are serialised by a lock);
    the other methods belong to the thread that opened it.

    Parameters
    ----------
    path : str or Path
        The database file (created with its folder if missing), or a folder holding
        :data:`LEDGER_NAME`.
    """

    def __init__(self, path, *, create: bool = True):
        p = Path(path)
        if p.is_dir() or p.suffix == "":
            p = p / LEDGER_NAME
        if not create and not p.is_file():
            raise OutputError("ledger", f"no sweep ledger at {p}")
        p.parent.mkdir(parents=True, exist_ok=True)
        self.path = p
        self._lock = threading.Lock()
        with self._writing("open"):
            self.db = sqlite3.connect(str(p), timeout=30.0, check_same_thread=False)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(_SCHEMA)
            self.db.commit()

    @contextlib.contextmanager
    def _writing(self, what: str):
        """SQLite's failures to write (a full disk, a read-only or corrupt file) as an
        :class:`OutputError` naming the ledger; what was committed before stays."""
        try:
            yield
        except sqlite3.DatabaseError as exc:
            raise OutputError("ledger", f"cannot {what} the sweep ledger {self.path}: {exc} "
                              "(the runs committed before are kept; free space or choose "
                              "another folder, then run the same command to resume)") from exc

    def close(self):
        self.db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- plan --------------------------------------------------------------------------
    def plan(self, spec) -> None:
        """Record the sweep's runs and metadata (idempotent)."""
        with self._writing("plan the runs in"), self.db:
            self.db.executemany(
                "INSERT OR IGNORE INTO plan VALUES (?, ?, ?, ?, ?, ?)",
                [(r.key, r.index, r.point, r.draw, r.controller, json.dumps(r.params))
                 for r in spec.runs])
            meta = {"name": spec.name, "file": str(spec.path or ""), "n_runs": str(spec.n_runs),
                    "keys": json.dumps(spec.keys), "created": str(time.time())}
            self.db.executemany("INSERT OR IGNORE INTO meta VALUES (?, ?)", list(meta.items()))
            self.db.execute("INSERT OR REPLACE INTO meta VALUES ('n_runs', ?)",
                            (str(spec.n_runs),))

    def done_keys(self) -> set:
        return {k for (k,) in self.db.execute("SELECT key FROM runs")}

    # --- runs --------------------------------------------------------------------------
    def write(self, rec) -> bool:
        """Commit one finished run; False if it was already there (or was interrupted)."""
        if rec.status == "interrupted":
            return False
        row = (rec.key, rec.index, rec.point, rec.draw, rec.controller,
               json.dumps(rec.params), rec.seed, rec.status, rec.message,
               json.dumps(rec.metrics), json.dumps(rec.final_rho_hat), rec.wall, rec.worker)
        with self._lock, self._writing("write a run to"), self.db:
            cur = self.db.execute(
                "INSERT OR IGNORE INTO runs VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row + (time.time(),))
        return cur.rowcount == 1

    def rows(self) -> list:
        """Every run row as a dict (``params`` and ``metrics`` decoded), in run order."""
        cur = self.db.execute("SELECT key, idx, point, draw, controller, params, seed, status, "
                              "message, metrics, final_rho_hat, wall, worker, finished FROM runs "
                              "ORDER BY idx, key")
        names = [d[0] for d in cur.description]
        out = []
        for row in cur:
            d = dict(zip(names, row))
            for k in ("params", "metrics", "final_rho_hat"):
                d[k] = json.loads(d[k])
            out.append(d)
        return out

    def count_by_key(self) -> dict:
        return {k: n for k, n in self.db.execute("SELECT key, COUNT(*) FROM runs GROUP BY key")}

    def status(self) -> dict:
        """Progress in any state: planned, finished by status, missing, last commit time."""
        meta = dict(self.db.execute("SELECT name, value FROM meta"))
        planned = self.db.execute("SELECT COUNT(*) FROM plan").fetchone()[0]
        by = dict(self.db.execute("SELECT status, COUNT(*) FROM runs GROUP BY status"))
        missing = self.db.execute("SELECT COUNT(*) FROM plan WHERE key NOT IN "
                                  "(SELECT key FROM runs)").fetchone()[0]
        last, wall = self.db.execute("SELECT MAX(finished), SUM(wall) FROM runs").fetchone()
        return {"name": meta.get("name", ""), "file": meta.get("file", ""), "planned": planned,
                "finished": sum(by.values()), "by_status": by, "missing": missing,
                "last_commit": last, "run_seconds": wall or 0.0, "path": str(self.path)}

    # --- export ------------------------------------------------------------------------
    def table(self) -> list:
        """Flat rows: run columns, each varied key, and ``<window>.<metric>[.<joint>]``."""
        out = []
        for d in self.rows():
            row = {k: d[k] for k in ("key", "idx", "point", "draw", "controller", "seed",
                                     "status", "message", "wall")}
            for k, v in d["params"].items():
                row[k] = v if not isinstance(v, (list, dict)) else json.dumps(v)
            for w, m in d["metrics"].items():
                for name, v in m.items():
                    if isinstance(v, list):
                        for j, x in enumerate(v):
                            row[f"{w}.{name}.{j}"] = x
                    else:
                        row[f"{w}.{name}"] = v
            out.append(row)
        return out

    def dataframe(self):
        """:meth:`table` as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - pandas comes with dask
            raise MissingDependencyError("pandas is needed for Ledger.dataframe (pip install "
                                         "pandas)") from exc
        return pd.DataFrame(self.table())

    def to_csv(self, path) -> Path:
        """Write :meth:`table` as CSV (stdlib csv; columns in first-seen order)."""
        import csv

        rows = self.table()
        cols = list(dict.fromkeys(k for r in rows for k in r))
        p = Path(path)
        with p.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
        return p

    def to_parquet(self, path) -> Path:
        """Write :meth:`table` as Parquet (needs pyarrow: ``pip install tvic[parquet]``)."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as exc:
            raise MissingDependencyError("Parquet export needs pyarrow (pip install "
                                         "'tvic[parquet]')") from exc
        rows = self.table()
        cols = list(dict.fromkeys(k for r in rows for k in r))
        data = {c: [r.get(c) for r in rows] for c in cols}
        pq.write_table(pa.table(data), str(path))
        return Path(path)
