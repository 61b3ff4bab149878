r"""The metric set of :func:`tvic.metrics.window_metrics`, every window in one compiled pass.

A sweep computes the metrics of each run right after the run, inside the worker thread,
without the GIL, and keeps only them (signals on request). The definitions are those of
:mod:`tvic.metrics` (per joint over the samples ``t_k = k dt`` of a closed window
``[t0, t1]``, ``k0 = ceil(t0/dt - 1e-9)``, ``k1 = floor(t1/dt + 1e-9)``):

.. math::

    \mathrm{rmse}_e = \sqrt{\tfrac{1}{N}\textstyle\sum_k e_k^2},\quad
    \mathrm{peak}_e = \max_k |e_k|,\quad
    \mathrm{rmse}_\tau = \sqrt{\tfrac{1}{N}\textstyle\sum_k \tau_{a,k}^2},\quad
    \overline{\tau} = \tfrac{1}{N}\textstyle\sum_k \tau_{a,k},\quad
    \mathrm{peak}_\tau = \max_k |\tau_{a,k}|,

``min_kd_eig`` = the smallest logged eigenvalue of sym(K_D) (NaN when one is not finite),
``max_V_rise`` = the largest ``V_{k+1} - V_k`` over steps with ``tau_e = 0`` at both ends and
no breakpoint in ``[t_k, t_{k+1}]`` (NaN when there is none).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..metrics import jsonable

__all__ = ["window_metrics_all", "window_bounds"]


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _kernel(e, tau, te, V, kd, t, bps, k0s, k1s, o_rmse_e, o_peak_e, o_rmse_tau, o_mean_tau,
            o_peak_tau, o_kd, o_rise, o_n):
    n_rows, n = e.shape
    for w in range(k0s.shape[0]):
        k0, k1 = k0s[w], min(k1s[w], n_rows - 1)
        cnt = max(k1 - k0 + 1, 0)
        o_n[w] = cnt
        for j in range(n):
            if cnt == 0:
                o_rmse_e[w, j] = np.nan
                o_peak_e[w, j] = np.nan
                o_rmse_tau[w, j] = np.nan
                o_mean_tau[w, j] = np.nan
                o_peak_tau[w, j] = np.nan
                continue
            se, pe, st, mt, pt = 0.0, -np.inf, 0.0, 0.0, -np.inf
            nan_e, nan_t = False, False
            for k in range(k0, k1 + 1):
                x = e[k, j]
                y = tau[k, j]
                se += x * x
                st += y * y
                mt += y
                if x != x:
                    nan_e = True
                elif abs(x) > pe:
                    pe = abs(x)
                if y != y:
                    nan_t = True
                elif abs(y) > pt:
                    pt = abs(y)
            o_rmse_e[w, j] = math.sqrt(se / cnt)
            o_peak_e[w, j] = np.nan if nan_e else pe
            o_rmse_tau[w, j] = math.sqrt(st / cnt)
            o_mean_tau[w, j] = mt / cnt
            o_peak_tau[w, j] = np.nan if nan_t else pt
        # smallest sym(K_D) eigenvalue: NaN unless every sample is finite
        m = np.inf
        fin = cnt > 0
        for k in range(k0, k1 + 1):
            if not np.isfinite(kd[k]):
                fin = False
                break
            if kd[k] < m:
                m = kd[k]
        o_kd[w] = m if fin else np.nan
        # largest rise of V over quiet steps
        best = -np.inf
        found = False
        if cnt >= 2:
            for k in range(k0, k1):
                quiet = True
                for j in range(n):
                    if te[k, j] != 0.0 or te[k + 1, j] != 0.0:
                        quiet = False
                        break
                if not quiet:
                    continue
                for b in bps:
                    if t[k] <= b + 1e-12 and t[k + 1] >= b - 1e-12:
                        quiet = False
                        break
                if not quiet:
                    continue
                d = V[k + 1] - V[k]
                if not found:
                    best = d
                    found = True
                elif d != d:
                    if best == best:
                        best = d
                elif d > best:
                    best = d
        o_rise[w] = best if found else np.nan


def window_bounds(windows, dt: float, log_every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """First and last logged sample index of each closed window ``(name, t0, t1)``."""
    h = dt * log_every
    k0 = [int(math.ceil(t0 / h - 1e-9)) if math.isfinite(t0) else 0 for _, t0, _ in windows]
    k1 = [int(math.floor(t1 / h + 1e-9)) if math.isfinite(t1) else 2**62 for _, _, t1 in windows]
    return (np.maximum(np.array(k0, dtype=np.int64), 0), np.array(k1, dtype=np.int64))


def window_metrics_all(result, windows) -> dict:
    """``{window name: metrics}`` of ``result`` over ``windows`` (``(name, t0, t1)`` [s]),
    the dicts :func:`tvic.metrics.window_metrics` returns (JSON-ready), in one compiled pass.
    """
    sig = result.signals
    e, tau = sig["e"], sig["tau_a"]
    n = e.shape[1]
    nw = len(windows)
    dt = float(result.meta.get("dt", 1.0))
    k0, k1 = window_bounds(windows, dt, int(result.meta.get("log_every", 1)))
    out = [np.empty((nw, n)) for _ in range(5)]
    kd, rise, cnt = np.empty(nw), np.empty(nw), np.empty(nw, dtype=np.int64)
    bps = np.asarray(result.meta.get("breakpoints", []), dtype=float).reshape(-1)
    _kernel(e, tau, sig["tau_e"], sig["V"], sig["kd_min_eig"], sig["t"], bps, k0, k1,
            *out, kd, rise, cnt)
    res = {}
    for w, (name, _, _) in enumerate(windows):
        res[name] = {"n_samples": int(cnt[w]), "rmse_e": jsonable(out[0][w]),
                     "peak_e": jsonable(out[1][w]), "rmse_tau": jsonable(out[2][w]),
                     "mean_tau": jsonable(out[3][w]), "peak_tau": jsonable(out[4][w]),
                     "min_kd_eig": jsonable(float(kd[w])), "max_V_rise": jsonable(float(rise[w]))}
    return res
