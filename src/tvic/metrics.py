"""Metrics on simulation results: RMSE, peak error, window means, Lyapunov checks.

All functions take time-first arrays and a window; the default window is the whole
horizon, every logged sample ``t_k = k dt``.
"""
from __future__ import annotations

import numpy as np

from . import _validate as V
from .errors import ValidationError

__all__ = ["window_mask", "rmse", "peak", "window_mean", "lyapunov_increase", "summary"]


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


def summary(result, window=None, load_window=None) -> dict:
    """The standard metric set of one run.

    Parameters
    ----------
    result : SimulationResult
    window : (t0, t1), optional
        Samples used for RMSE and peak values (default: all).
    load_window : (t0, t1), optional
        ``(t0, t1]`` for the mean actuation under load (e.g. the paper's (10, 14]).

    Returns
    -------
    dict
        ``rmse_position`` [rad], ``rmse_torque`` [Nm], ``peak_error`` [rad] per joint,
        ``rho_hat_final``, ``mean_tau_load`` [Nm] (with ``load_window``), and for runs with a
        sliding variable (MRAC) ``max_lyapunov_increase`` [J] with its time and
        ``min_kd_eigenvalue``.
    """
    s = result.signals
    t = s["t"]
    if result.status != "ok" or t.size == 0:
        return {"status": result.status, "message": result.message}
    m = window_mask(t, window)
    out = {
        "status": result.status,
        "rmse_position": rmse(s["e"], m).tolist(),
        "rmse_torque": rmse(s["tau_a"], m).tolist(),
        "peak_error": peak(s["e"], m).tolist(),
        "rho_hat_final": s["rho_hat"][-1].tolist() if s["rho_hat"].size else [],
    }
    if load_window is not None:
        out["mean_tau_load"] = window_mean(s["tau_a"], window_mask(t, load_window, left_open=True)).tolist()
    if np.any(np.isfinite(s["kd_min_eig"])):
        inc, t_inc = lyapunov_increase(t, s["V"], s["tau_e"], result.meta.get("breakpoints", []))
        out["max_lyapunov_increase"] = inc
        out["max_lyapunov_increase_time"] = t_inc
        out["min_kd_eigenvalue"] = float(np.nanmin(s["kd_min_eig"]))
    return out
