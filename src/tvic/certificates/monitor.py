r"""Online Lyapunov monitor (deliverable 4 of issue 4): flag rises of the logged V.

Every simulation logs V at every sample: Theorem 1's
:math:`V = \tfrac12(s^T M s + \tilde\rho^T\Gamma\tilde\rho)` for MRAC (``V' = -s^T K_D s``
while ``tau_e = 0`` and the reference is smooth) and Remark 1's
:math:`V = \tfrac12 z^T H z + \tfrac12 e^T\beta e` for the model-based law (decreasing under
(3)). :func:`lyapunov_monitor` scans consecutive samples ``(t_k, t_{k+1})`` and flags every
rise ``V_{k+1} - V_k > tol_k`` on steps where

- ``tau_e = 0`` at both samples (a load may inject energy), and
- no declared breakpoint (``meta["breakpoints"]``) lies in ``[t_k, t_{k+1}]`` (the desired
  velocity or K may jump there, and s and V with them).

For MRAC runs a rise is *explained* when the logged ``kd_min_eig`` (smallest eigenvalue of
``sym K_D``) is ``<= 0`` at either end of the step (Theorem 1's hypothesis fails there); an
unexplained rise contradicts ``V' = -s^T K_D s`` and points at an integration or
implementation error.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ._base import Row, jsonable

__all__ = ["MonitorReport", "Episode", "lyapunov_monitor"]


@dataclass(frozen=True)
class Episode:
    """Consecutive flagged steps: ``V`` rises on ``[start, end]``."""

    start: float       #: first flagged step's left time [s]
    end: float         #: last flagged step's right time [s]
    n_steps: int       #: flagged steps in the episode
    total_rise: float  #: sum of the flagged rises [J]
    max_rise: float    #: largest single-step rise [J]
    kd_min: float      #: smallest logged kd_min_eig over the episode (NaN if not logged)
    explained: bool    #: every step explained by K_D indefinite (MRAC)

    def to_dict(self):
        return jsonable(self.__dict__)


@dataclass(frozen=True, eq=False)
class MonitorReport:
    """Result of :func:`lyapunov_monitor`.

    Attributes
    ----------
    t_left, rise : ndarray
        Left time [s] and size [J] of every flagged step.
    explained : ndarray of bool
        Per flagged step: K_D indefinite at either end (MRAC; False when not logged).
    episodes : tuple of Episode
    n_steps, n_checked, n_load, n_breakpoint : int
        Steps in the run, checked, skipped because ``tau_e != 0``, skipped at breakpoints.
    tol_abs, tol_rel : float
        Tolerance ``tol_k = tol_abs + tol_rel max(|V_k|, |V_k+1|)``.
    has_kd : bool
        The run logged a finite ``kd_min_eig`` (an MRAC run).
    t, dV : ndarray
        Per-step left times and ``-(V_k+1 - V_k)`` (NaN on skipped steps), for plots.
    """

    t_left: np.ndarray
    rise: np.ndarray
    explained: np.ndarray
    episodes: tuple
    n_steps: int
    n_checked: int
    n_load: int
    n_breakpoint: int
    tol_abs: float
    tol_rel: float
    has_kd: bool
    t: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    dV: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def n_rises(self) -> int:
        return int(self.rise.size)

    @property
    def n_unexplained(self) -> int:
        return int(np.count_nonzero(~self.explained)) if self.has_kd else self.n_rises

    @property
    def max_rise(self) -> float:
        return float(self.rise.max()) if self.rise.size else 0.0

    @property
    def passed(self) -> bool:
        """No rise of V while tau_e = 0."""
        return self.n_rises == 0

    @property
    def rows(self) -> list[Row]:
        i = int(np.argmax(self.rise)) if self.rise.size else -1
        tw = float(self.t_left[i]) if i >= 0 else float("nan")
        note = (f"{self.n_checked} of {self.n_steps} steps checked ({self.n_load} with tau_e != 0 "
                f"and {self.n_breakpoint} at breakpoints skipped); {self.n_rises} rises in "
                f"{len(self.episodes)} episodes, total {float(self.rise.sum()):.4g} J")
        rows = [Row("V non-increasing while tau_e = 0 (Lyapunov monitor)", self.passed,
                    -self.max_rise, tw, "pass" if self.passed else "fail", False, note)]
        if self.has_kd:
            ok = self.n_unexplained == 0
            j = int(np.flatnonzero(~self.explained)[0]) if not ok else -1
            rows.append(Row("every rise of V where K_D is indefinite (V' = -s^T K_D s)", ok,
                            -float(self.rise[~self.explained].max()) if not ok else 0.0,
                            float(self.t_left[j]) if j >= 0 else float("nan"),
                            "pass" if ok else "fail", False,
                            f"{self.n_unexplained} rises where sym(K_D) > 0 at both ends"))
        return rows

    def series(self):
        return [("-dV per step (V falls: >= 0) [J]", self.t, self.dV)]

    def to_dict(self) -> dict:
        return jsonable({
            "kind": "monitor", "passed": self.passed, "n_rises": self.n_rises,
            "n_unexplained": self.n_unexplained, "max_rise": self.max_rise,
            "n_steps": self.n_steps, "n_checked": self.n_checked, "n_load": self.n_load,
            "n_breakpoint": self.n_breakpoint, "tol_abs": self.tol_abs, "tol_rel": self.tol_rel,
            "episodes": [e.to_dict() for e in self.episodes],
            "rows": [r._asdict() for r in self.rows],
        })


def lyapunov_monitor(result, tol: float | None = None, *, rtol: float = 1e-9) -> MonitorReport:
    """Flag rises of the logged Lyapunov function while ``tau_e = 0`` (see module docstring).

    Parameters
    ----------
    result : SimulationResult or dict
        A run (its ``signals`` ``t``, ``V``, ``tau_e``, optional ``kd_min_eig``, and
        ``meta["breakpoints"]``), or a dict with those arrays (and ``"breakpoints"``).
    tol : float, optional
        Absolute tolerance [J]; default ``1e-12 max(1, max |V|)``.
    rtol : float
        Relative tolerance on ``max(|V_k|, |V_k+1|)``.

    Returns
    -------
    MonitorReport
    """
    from ..simulation.result import SimulationResult

    if isinstance(result, SimulationResult):
        sig, bps = result.signals, result.meta.get("breakpoints", [])
    elif isinstance(result, dict):
        sig, bps = result, result.get("breakpoints", [])
    else:
        raise ValidationError("result", "a SimulationResult or a dict of signals", result)
    t = V.array("t", sig.get("t"), (None,))
    m = t.size
    if m < 2:
        raise ValidationError("t", "at least two samples", m)
    if np.any(np.diff(t) <= 0):
        raise ValidationError("t", "strictly increasing times", t)
    Vv = V.array("V", sig.get("V"), (m,))
    te = sig.get("tau_e")
    te = np.zeros((m, 1)) if te is None else V.array("tau_e", te)
    if te.shape[0] != m:
        raise ValidationError("tau_e", f"{m} samples (first dimension)", f"shape {te.shape}")
    te = te.reshape(m, -1)
    kd = sig.get("kd_min_eig")
    kd = None if kd is None else V.array("kd_min_eig", kd, (m,), finite=False)
    has_kd = kd is not None and bool(np.all(np.isfinite(kd)))
    bps = V.array("breakpoints", list(bps) if bps is not None else [], (None,))
    rtol = V.scalar("rtol", rtol, nonneg=True)
    tol_abs = 1e-12 * max(1.0, float(np.max(np.abs(Vv)))) if tol is None else V.scalar("tol", tol, nonneg=True)

    ta, tb = t[:-1], t[1:]
    dV = Vv[1:] - Vv[:-1]
    load = np.any(te[:-1] != 0, axis=1) | np.any(te[1:] != 0, axis=1)
    eps = 1e-9 * (tb - ta)
    at_bp = np.zeros(m - 1, dtype=bool)
    for b in bps:
        at_bp |= (ta - eps <= b) & (b <= tb + eps)
    checked = ~load & ~at_bp
    thr = tol_abs + rtol * np.maximum(np.abs(Vv[:-1]), np.abs(Vv[1:]))
    flag = checked & (dV > thr)
    idx = np.flatnonzero(flag)
    if has_kd:
        expl = (kd[:-1] <= 0) | (kd[1:] <= 0)
    else:
        expl = np.zeros(m - 1, dtype=bool)
    episodes = []
    if idx.size:
        cuts = np.flatnonzero(np.diff(idx) > 1) + 1
        for g in np.split(idx, cuts):
            episodes.append(Episode(float(ta[g[0]]), float(tb[g[-1]]), int(g.size),
                                    float(dV[g].sum()), float(dV[g].max()),
                                    float(min(kd[g].min(), kd[g + 1].min())) if has_kd else float("nan"),
                                    bool(np.all(expl[g])) if has_kd else False))
    series = np.where(checked, -dV, np.nan)
    return MonitorReport(ta[idx], dV[idx], expl[idx], tuple(episodes), m - 1,
                         int(np.count_nonzero(checked)), int(np.count_nonzero(load)),
                         int(np.count_nonzero(at_bp & ~load)), float(tol_abs), float(rtol),
                         has_kd, ta, series)
