"""Metrics on simulation results: RMSE, peak error, window means, Lyapunov checks.

All functions take time-first arrays and a window; the default window is the whole
horizon, every logged sample ``t_k = k dt``.

The one metric set of tvic (``tvic simulate``'s metrics.json, ``tvic reproduce``'s claims,
:meth:`tvic.simulation.SimulationResult.metrics`), per joint unless stated, over the samples
``t_k = k dt`` in a closed window ``[t0, t1]``: ``rmse_e`` = sqrt(mean e^2) [rad], ``peak_e`` =
max |e| [rad], ``rmse_tau`` = sqrt(mean tau_a^2) [Nm], ``mean_tau`` = mean tau_a [Nm],
``peak_tau`` = max |tau_a| [Nm], ``min_kd_eig`` = min of the smallest eigenvalue of sym(K_D)
(MRAC only), ``max_V_rise`` = the largest rise of the logged V between consecutive samples
while tau_e = 0 and no breakpoint intervenes [J] (:func:`lyapunov_increase`; negative when V
never rises), ``n_samples`` (:func:`window_metrics`, units in :data:`METRIC_UNITS`).
"""
from __future__ import annotations

import math

import numpy as np

from . import _validate as V
from .errors import ValidationError

__all__ = ["window_mask", "rmse", "peak", "window_mean", "lyapunov_increase", "summary",
           "window_metrics", "METRIC_UNITS", "jsonable"]

#: Units of the metrics (module docstring).
METRIC_UNITS = {"rmse_e": "rad", "peak_e": "rad", "rmse_tau": "Nm", "mean_tau": "Nm",
                "peak_tau": "Nm", "min_kd_eig": "kg m^2/s", "max_V_rise": "J", "n_samples": "-"}


def window_mask(t: np.ndarray, window=None, *, left_open: bool = False) -> np.ndarray:
    """Boolean mask of samples in ``[t0, t1]`` (or ``(t0, t1]`` with ``left_open``).

    ``window=None`` selects all samples. A window with no sample is an error.
    """
    t = np.asarray(t, dtype=float)
    if window is None:
        return np.ones(t.shape, dtype=bool)
    if len(window) != 2:
        raise ValidationError("window", "a pair (t0, t1) [s]", window)
    t0 = V.scalar("window[0]", window[0])
    t1 = V.scalar("window[1]", window[1])
    if not t1 >= t0:
        raise ValidationError("window", "t1 >= t0", window)
    eps = 1e-9 * max(1.0, abs(t1))
    lo = (t > t0 + eps) if left_open else (t >= t0 - eps)
    m = lo & (t <= t1 + eps)
    if not m.any():
        raise ValidationError("window", f"a window containing logged samples (t in [{t[0]}, {t[-1]}])",
                              window)
    return m


def rmse(x: np.ndarray, mask=None) -> np.ndarray:
    """Per-column root-mean-square of ``x`` (n_samples, n) over the masked samples."""
    x = np.asarray(x, dtype=float)
    if mask is not None:
        x = x[mask]
    return np.sqrt(np.mean(x**2, axis=0))


def peak(x: np.ndarray, mask=None) -> np.ndarray:
    """Per-column maximum absolute value."""
    x = np.asarray(x, dtype=float)
    if mask is not None:
        x = x[mask]
    return np.max(np.abs(x), axis=0)


def window_mean(x: np.ndarray, mask) -> np.ndarray:
    """Per-column mean over the masked samples."""
    return np.mean(np.asarray(x, dtype=float)[mask], axis=0)


def quiet_steps(t, tau_e, breakpoints) -> np.ndarray:
    """Mask of the steps ``k -> k+1`` with ``tau_e = 0`` at both samples and no breakpoint
    in ``[t_k, t_{k+1}]`` (where the reference may jump, V may jump with it)."""
    t = np.asarray(t)
    quiet = np.all(np.asarray(tau_e) == 0.0, axis=1)
    ok = quiet[:-1] & quiet[1:]
    for b in breakpoints:
        ok &= ~((t[:-1] <= b + 1e-12) & (t[1:] >= b - 1e-12))
    return ok


def lyapunov_increase(t, V, tau_e, breakpoints) -> tuple[float, float]:
    """Largest rise of ``V`` between consecutive samples over quiet steps
    (:func:`quiet_steps`), and the time where it starts. Negative if V never rises."""
    dV = np.diff(np.asarray(V, dtype=float))
    ok = quiet_steps(t, tau_e, breakpoints)
    if not ok.any():
        return float("nan"), float("nan")
    d = np.where(ok, dV, -np.inf)
    k = int(np.argmax(d))
    return float(d[k]), float(np.asarray(t)[k])


def _window_index(n: int, t0: float, t1: float, dt: float) -> slice:
    k0 = int(math.ceil(t0 / dt - 1e-9)) if math.isfinite(t0) else 0
    k1 = int(math.floor(t1 / dt + 1e-9)) if math.isfinite(t1) else n - 1
    return slice(max(k0, 0), min(k1 + 1, n))


def jsonable(x):
    """``x`` for JSON: arrays and tuples as lists, non-finite floats as None."""
    if isinstance(x, np.ndarray):
        return [jsonable(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def window_metrics(result, t0: float = 0.0, t1: float = math.inf) -> dict:
    """The metric set (module docstring) of one run over the closed window ``[t0, t1]`` [s].

    Samples are the grid points ``t_k = k dt`` with ``t0 <= t_k <= t1`` (to 1e-9 dt). A
    diverged or interrupted run contributes the samples it has; a window without samples
    gives ``None`` values. JSON-ready: lists per joint, non-finite values as ``None``.
    """
    sig = result.signals
    t = sig["t"]
    # spacing of the samples: dt times log_every (the samples are t_k = k dt log_every)
    dt = float(result.meta["dt"]) * int(result.meta.get("log_every", 1)) \
        if "dt" in result.meta else float(t[1] - t[0] if t.size > 1 else 1.0)
    w = _window_index(t.shape[0], t0, t1, dt)
    mask = np.zeros(t.shape[0], dtype=bool)
    mask[w] = True
    n = int(mask.sum())
    out = {"n_samples": n}
    if n == 0:
        nan = np.full(sig["e"].shape[1], np.nan)
        out.update(rmse_e=nan, peak_e=nan, rmse_tau=nan, mean_tau=nan, peak_tau=nan)
    else:
        out.update(rmse_e=rmse(sig["e"], mask), peak_e=peak(sig["e"], mask),
                   rmse_tau=rmse(sig["tau_a"], mask), mean_tau=window_mean(sig["tau_a"], mask),
                   peak_tau=peak(sig["tau_a"], mask))
    kd = sig["kd_min_eig"][w]
    out["min_kd_eig"] = float(np.min(kd)) if kd.size and np.all(np.isfinite(kd)) else float("nan")
    rise = float("nan")
    if n >= 2:
        rise, _ = lyapunov_increase(t[w], sig["V"][w], sig["tau_e"][w],
                                    result.meta.get("breakpoints", []))
    out["max_V_rise"] = rise
    return {k: jsonable(v) for k, v in out.items()}


def summary(result, window=None, load_window=None) -> dict:
    """The metric set of one run (the names of metrics.json).

    Parameters
    ----------
    result : SimulationResult
    window : (t0, t1), optional
        The closed window [s] of the metrics (default: the whole run).
    load_window : (t0, t1), optional
        A second window [s] whose metrics go under ``"load"`` (e.g. the paper's [10, 14]).

    Returns
    -------
    dict
        :func:`window_metrics` over ``window``, plus ``status``, ``message``,
        ``final_rho_hat`` [model units] and, with ``load_window``, ``load`` (the metrics over
        it).
    """
    s = result.signals
    t0, t1 = (0.0, math.inf) if window is None else window
    out = {"status": result.status, "message": result.message,
           **window_metrics(result, t0, t1),
           "final_rho_hat": jsonable(s["rho_hat"][-1]) if s["rho_hat"].size else []}
    if load_window is not None:
        out["load"] = window_metrics(result, *load_window)
    return out
