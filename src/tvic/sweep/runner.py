r"""Running a sweep into its ledger: threads on this machine, or Dask.

:func:`run_sweep` plans the sweep in the ledger, skips every run already there (resume),
and runs the rest:

- ``backend="threads"`` (default): ``workers`` threads in this process, runs committed as
  each finishes;
- ``backend="dask"``: each task is a batch of ``spec.batch`` runs (:func:`tvic.sweep.batch.
  run_batch` on the worker), sent to the scheduler at ``scheduler`` or, without one, to a
  local cluster of ``workers`` processes; the results flow into the same ledger in this
  process as each task finishes. A worker that dies takes its running task with it; the
  scheduler runs that task again elsewhere, and a run whose key is already in the ledger is
  not written twice.

Signals of the runs marked ``keep`` go to ``<folder>/signals/<index>_<key>.npz``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError, ValidationError
from .batch import run_batch
from .ledger import Ledger
from .spec import take_built

__all__ = ["run_sweep", "SweepRun", "BACKENDS"]

BACKENDS = ("threads", "dask")


@dataclass
class SweepRun:
    """What :func:`run_sweep` did."""

    status: str
    written: int
    skipped: int
    planned: int
    seconds: float
    scenario_steps: int = 0
    errors: list = field(default_factory=list)


def _save_signals(folder: Path, rec):
    if rec.signals is None:
        return
    d = folder / "signals"
    d.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(d / f"{rec.index:06d}_{rec.key[:16]}.npz", **rec.signals)
    rec.signals = rec.meta = None


def run_sweep(spec, folder, *, backend: str = "threads", workers: int = 2,
              scheduler: str | None = None, progress=None,
              stop: threading.Event | None = None) -> SweepRun:
    """Run the missing runs of ``spec`` into ``folder/ledger.sqlite``.

    Parameters
    ----------
    spec : SweepSpec
    folder : str or Path
        The sweep's folder (ledger, kept signals).
    backend : {"threads", "dask"}
    workers : int
        Threads (threads backend) or local worker processes (dask without ``scheduler``).
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:8786``); implies ``backend="dask"``.
    progress : callable, optional
        ``progress(done, total, record)`` after each committed run (``done`` counts the
        runs in the ledger).
    stop : threading.Event, optional
        Set it to stop (as Ctrl-C does): running runs stop at their next chunk.

    Returns
    -------
    SweepRun
        ``status`` ``"ok"`` (every planned run is in the ledger) or ``"interrupted"``.
    """
    if backend not in BACKENDS:
        raise ValidationError("backend", f"one of {list(BACKENDS)}", backend)
    if scheduler is not None:
        backend = "dask"
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValidationError("workers", "an integer >= 1", workers)
    folder = Path(folder)
    stop = stop if stop is not None else threading.Event()
    t0 = time.perf_counter()
    with Ledger(folder) as led:
        led.plan(spec)
        have = led.done_keys()
        todo, seen = [], set()
        for r in spec.runs:
            if r.key in have or r.key in seen:
                continue
            seen.add(r.key)
            todo.append(r)
        skipped = spec.n_runs - len(todo)
        for r in spec.runs:  # scenarios the validation built for runs that will not run here
            if r.key in have or backend != "threads":
                take_built(r.key, spec.base_dir)
        state = {"written": 0, "done": len(have & {r.key for r in spec.runs}), "steps": 0}
        written = set()  # indices of the runs this call wrote

        def store(rec):
            """Signals and ledger row of a finished run (in the thread that ran it)."""
            if rec.status == "interrupted":
                return
            _save_signals(folder, rec)
            if led.write(rec):
                written.add(rec.index)

        def count(rec):
            """Counters and progress (in this thread)."""
            if rec.status == "interrupted":
                return
            if rec.index in written:
                state["written"] += 1
                state["done"] += 1
                state["steps"] += rec.n_steps
            if progress is not None:
                progress(state["done"], spec.n_runs, rec)

        def commit(rec):
            store(rec)
            count(rec)

        status = "ok"
        try:
            if todo:
                if backend == "threads":
                    run_batch(todo, spec.base_dir, threads=workers, stop=stop, on_record=count,
                              commit=store)
                else:
                    _run_dask(spec, todo, workers, scheduler, commit, stop)
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            for r in todo:  # those of runs that did not start
                take_built(r.key, spec.base_dir)
        if stop.is_set():
            status = "interrupted"
        missing = led.status()["missing"]
        if status == "ok" and missing:
            status = "interrupted"
    return SweepRun(status, state["written"], skipped, spec.n_runs, time.perf_counter() - t0,
                    state["steps"])


def _batch_task(runs, base_dir):
    """A Dask task: one batch of runs on the worker's threads (signals travel back)."""
    from dask.distributed import get_worker

    try:
        threads = max(1, int(get_worker().state.nthreads))
    except Exception:  # noqa: BLE001 - outside a worker, or an older Dask
        threads = 1
    return run_batch(runs, base_dir, threads=threads)


def _run_dask(spec, todo, workers, scheduler, commit, stop):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise MissingDependencyError("the Dask backend needs dask.distributed (pip install "
                                     "'tvic[dask]')") from exc
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        batches = [todo[i:i + spec.batch] for i in range(0, len(todo), spec.batch)]
        futs = [client.submit(_batch_task, b, str(spec.base_dir), pure=False, retries=3)
                for b in batches]
        ac = as_completed(futs)
        try:
            for fut in ac:
                for rec in fut.result():
                    commit(rec)
                if stop.is_set():
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            for f in futs:
                f.cancel()
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
