"""Simulation results: arrays (time-first), metadata, status; saved to standard files."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .layout import DESCRIPTIONS, UNITS  # the one log layout


@dataclass
class SimulationResult:
    """One closed-loop run.

    Attributes
    ----------
    signals : dict of str to ndarray
        Time-first arrays, ``signals["q"].shape == (n_samples, n_dof)``; see :data:`UNITS`.
    status : str
        ``"ok"``, ``"diverged"`` (a value left its bound or turned non-finite), ``"failed"``
        (a chain element or a solver budget stopped the run) or ``"interrupted"``; the
        arrays then end at the last sample computed.
    message : str
        Human-readable account of a failure ("" when ok).
    meta : dict
        Plant, controller, dt, horizon, options and breakpoints (JSON-serialisable).
    """

    signals: dict
    status: str = "ok"
    message: str = ""
    meta: dict = field(default_factory=dict)

    def __getattr__(self, name):
        sig = self.__dict__.get("signals")
        if sig is not None and name in sig:
            return sig[name]
        raise AttributeError(name)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def chain(self) -> dict:
        """What each chain element did: ``{name: {"count", "first_t", "last_t"}}`` (ticks at
        which it changed the signal, first and last time [s])."""
        return self.meta.get("chain_counters", {})

    @property
    def n_samples(self) -> int:
        return int(self.signals["t"].shape[0])

    def metrics(self, window=None, load_window=None) -> dict:
        """Default metric set (see :func:`tvic.metrics.summary`)."""
        from ..metrics import summary

        return summary(self, window=window, load_window=load_window)

    def plot(self, out_dir=None, **kw):
        """Standard figures (see :func:`tvic.plotting.plot_result`)."""
        from ..plotting import plot_result

        return plot_result(self, out_dir=out_dir, **kw)

    def save(self, directory, name: str = "signals") -> Path:
        """Write ``<name>.npz`` (arrays, with names, units and descriptions inside) and
        ``<name>.json`` (status, message, meta) into ``directory``.

        Each file is written under a temporary name and renamed into place, the JSON last:
        a reader finds the old pair, or the new NPZ beside the old JSON, never a part of a
        file. (:meth:`tvic.study.StudyResult.save` writes whole folders atomically.)
        """
        from .._io import atomic_write

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.asarray(v) for k, v in self.signals.items()}
        units = np.array(json.dumps({k: UNITS.get(k, "") for k in arrays}))
        desc = np.array(json.dumps({k: DESCRIPTIONS.get(k, "") for k in arrays}))
        atomic_write(d / f"{name}.npz", lambda f: np.savez_compressed(
            f, __units__=units, __descriptions__=desc, **arrays))
        atomic_write(d / f"{name}.json", json.dumps(
            {"status": self.status, "message": self.message, "meta": self.meta},
            indent=2, default=_json_default))
        return d / f"{name}.npz"

    @classmethod
    def load(cls, directory, name: str = "signals") -> "SimulationResult":
        """Read what :meth:`save` wrote; :class:`tvic.errors.ResultFileError` when a file is
        missing, truncated or not a tvic result."""
        import zipfile

        from ..errors import ResultFileError

        d = Path(directory)
        try:
            with np.load(d / f"{name}.npz", allow_pickle=False) as z:
                signals = {k: z[k] for k in z.files if not k.startswith("__")}
            info = json.loads((d / f"{name}.json").read_text())
            return cls(signals, info["status"], info["message"], info["meta"])
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
            raise ResultFileError(f"{d / name}: not a readable tvic result "
                                  f"({type(exc).__name__}: {exc})") from None


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
