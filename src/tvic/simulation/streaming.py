r"""Window metrics accumulated as a run proceeds: constant memory, whatever the horizon.

The metric set of :func:`tvic.metrics.window_metrics` (its names and units), per joint over
the logged samples ``t_k = k h`` (``h = dt * log_every``) of each closed window
``[t0, t1]``, ``k0 = ceil(t0/h - 1e-9)``, ``k1 = floor(t1/h + 1e-9)``:

.. math::

    \mathrm{rmse}_e = \sqrt{\tfrac{1}{N}\textstyle\sum_k e_k^2},\quad
    \mathrm{peak}_e = \max_k |e_k|,\quad
    \mathrm{rmse}_\tau = \sqrt{\tfrac{1}{N}\textstyle\sum_k \tau_{a,k}^2},\quad
    \overline{\tau} = \tfrac{1}{N}\textstyle\sum_k \tau_{a,k},\quad
    \mathrm{peak}_\tau = \max_k |\tau_{a,k}|,

``min_kd_eig`` = the smallest logged eigenvalue of sym(K_D) (NaN when one is not finite),
``max_V_rise`` = the largest ``V_{k+1} - V_k`` over steps with ``tau_e = 0`` at both ends and
no breakpoint in ``[t_k, t_{k+1}]`` (NaN when there is none).

:class:`WindowAccumulator` holds the running sums of every window (and, for compiled
code, the same arrays as a :class:`WinRec`, its ``record``). One kernel, :func:`fold_sample`,
folds one sample into them: the engine's loop calls it (through :func:`fold_row`) for each
row as it logs it (:func:`tvic.simulation.simulate` with ``windows=``; with
``keep_signals=False`` the log is one row that each sample overwrites), and
:meth:`~WindowAccumulator.update` for each row of a block of a log already written
(:func:`tvic.sweep.metrics.window_metrics_all` folds a whole log in one block). The sums run
in the order of the samples, so both give the same numbers bit for bit.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .._nb import inline_kernel

__all__ = ["WindowAccumulator", "WinRec", "window_bounds", "fold_row", "fold_sample"]


def window_bounds(windows, dt: float, log_every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """First and last logged sample index of each closed window ``(name, t0, t1)`` [s]."""
    h = dt * log_every
    k0 = [int(math.ceil(t0 / h - 1e-9)) if math.isfinite(t0) else 0 for _, t0, _ in windows]
    k1 = [int(math.floor(t1 / h + 1e-9)) if math.isfinite(t1) else 2**62 for _, _, t1 in windows]
    return (np.maximum(np.array(k0, dtype=np.int64), 0), np.array(k1, dtype=np.int64))


class WinRec(NamedTuple):
    """The running sums of a run's windows, as the compiled code sees them (the arrays of
    a :class:`WindowAccumulator`, updated in place)."""

    h: float             #: time between logged samples [s]
    bps: np.ndarray      #: breakpoints [s]
    k0s: np.ndarray      #: (n_windows,) first sample of each window
    k1s: np.ndarray      #: (n_windows,) last sample of each window
    F: np.ndarray        #: (7, n_windows, n): sum e^2, peak |e|, sum tau^2, sum tau,
    #: peak |tau|, NaN in e, NaN in tau
    B: np.ndarray        #: (5, n_windows): count, min kd, kd all finite, best V rise, found
    prev_te: np.ndarray  #: (n,) the previous sample's tau_e
    prev: np.ndarray     #: (3,) the previous sample's V, its time, whether there is one
    cols: np.ndarray     #: (5,) offsets of e, tau_a, tau_e, V, kd_min_eig in a log row


@inline_kernel
def fold_sample(W, k, e, tau, te, V, kd):
    """Fold sample ``k`` (``e``, ``tau``, ``te`` shape (n,), ``V``, ``kd`` scalars) into the
    sums of ``W``; samples come in order. The engine calls it for each row it logs
    (:func:`tvic.simulation.engine.run` with a log that folds), :func:`_fold` for each row
    of a block: one implementation, the same numbers bit for bit."""
    F, B, prev, prev_te, bps = W.F, W.B, W.prev, W.prev_te, W.bps
    n = prev_te.shape[0]  # a compile-time constant in a specialised loop (e's is not)
    t = k * W.h
    quiet = prev[2] > 0.0
    if quiet:
        for j in range(n):
            if te[j] != 0.0 or prev_te[j] != 0.0:
                quiet = False
                break
    if quiet:
        for b in bps:
            if prev[1] <= b + 1e-12 and t >= b - 1e-12:
                quiet = False
                break
    d = V - prev[0]
    for w in range(W.k0s.shape[0]):
        if k < W.k0s[w] or k > W.k1s[w]:
            continue
        B[0, w] += 1.0
        for j in range(n):
            x = e[j]
            y = tau[j]
            F[0, w, j] += x * x
            F[2, w, j] += y * y
            F[3, w, j] += y
            if x != x:
                F[5, w, j] = 1.0
            elif abs(x) > F[1, w, j]:
                F[1, w, j] = abs(x)
            if y != y:
                F[6, w, j] = 1.0
            elif abs(y) > F[4, w, j]:
                F[4, w, j] = abs(y)
        if not np.isfinite(kd):
            B[2, w] = 0.0
        elif kd < B[1, w]:
            B[1, w] = kd
        # the step (k - 1, k) counts when both ends are in the window
        if quiet and k - 1 >= W.k0s[w]:
            if B[4, w] == 0.0:
                B[3, w] = d
                B[4, w] = 1.0
            elif d != d:
                if B[3, w] == B[3, w]:
                    B[3, w] = d
            elif d > B[3, w]:
                B[3, w] = d
    prev[0] = V
    prev[1] = t
    prev[2] = 1.0
    for j in range(n):
        prev_te[j] = te[j]


@inline_kernel
def fold_row(W, k, r):
    """Fold the log row ``r`` (shape (width,)) of sample ``k`` (:func:`fold_sample`)."""
    n = W.prev_te.shape[0]
    c = W.cols
    fold_sample(W, k, r[c[0]:c[0] + n], r[c[1]:c[1] + n], r[c[2]:c[2] + n], r[c[3]],
                r[c[4]])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _fold(W, row0, e, tau, te, V, kd):
    """Fold rows ``row0 ..`` (arrays time-first) into the sums of ``W``."""
    for r in range(e.shape[0]):
        fold_sample(W, row0 + r, e[r], tau[r], te[r], V[r], kd[r])


def _finite(values: list) -> list:
    """JSON-ready numbers: non-finite ones as None."""
    return [v if math.isfinite(v) else None for v in values]


class WindowAccumulator:
    """Running window metrics of one run (see the module docstring).

    Parameters
    ----------
    windows : sequence of (name, t0, t1)
        Closed windows [s]; ``t1 = inf`` means to the end.
    n_dof : int
        Joints.
    dt : float
        Integration step [s].
    log_every : int
        Logged every k-th step (the samples are ``t_k = k dt log_every``).
    breakpoints : sequence of float
        Times [s] where the task or the load jumps (steps across them are left out of
        ``max_V_rise``).
    layout : LogLayout, optional
        The log's layout, for the engine to fold its rows as it logs them
        (:attr:`record`).

    Attributes
    ----------
    record : WinRec
        The sums as the compiled code sees them (the same arrays).
    next_row : int
        The next sample to fold (set by the engine's driver after an in-loop fold).
    """

    def __init__(self, windows, n_dof: int, dt: float, log_every: int = 1, breakpoints=(),
                 layout=None):
        self.names = [str(w[0]) for w in windows]
        nw = len(self.names)
        self.h = float(dt) * int(log_every)
        self.k0, self.k1 = window_bounds(windows, dt, log_every)
        self.bps = np.asarray(breakpoints, dtype=float).reshape(-1)
        self.F = np.zeros((7, nw, n_dof))
        self.F[1] = -np.inf
        self.F[4] = -np.inf
        self.B = np.zeros((5, nw))
        self.B[1] = np.inf
        self.B[2] = 1.0
        self.prev_te = np.zeros(n_dof)
        self.prev = np.zeros(3)
        self.next_row = 0
        cols = np.zeros(5, dtype=np.int64)
        if layout is not None:
            cols[:] = [layout.offset(f) for f in ("e", "tau_a", "tau_e", "V", "kd_min_eig")]
        self.record = WinRec(self.h, self.bps, self.k0, self.k1, self.F, self.B,
                             self.prev_te, self.prev, cols)

    def update(self, signals: dict, n_rows: int | None = None) -> None:
        """Fold the first ``n_rows`` rows of ``signals`` (time-first arrays ``e``, ``tau_a``,
        ``tau_e``, ``V``, ``kd_min_eig``), the samples following those already folded."""
        e = signals["e"]
        m = e.shape[0] if n_rows is None else int(n_rows)
        if m <= 0:
            return
        _fold(self.record, self.next_row, e[:m], signals["tau_a"][:m], signals["tau_e"][:m],
              signals["V"][:m], signals["kd_min_eig"][:m])
        self.next_row += m

    def result(self) -> dict:
        """``{window name: metrics}``, the dicts of :func:`tvic.metrics.window_metrics`
        (JSON-ready: lists per joint, non-finite values as None)."""
        F, B = self.F, self.B
        cnt = B[0]
        # every window at once (the same operations per element as one window at a time)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(cnt > 0, cnt, np.nan)[:, None]
            cols = [np.sqrt(F[0] / c), np.where(F[5] > 0, np.nan, F[1]), np.sqrt(F[2] / c),
                    F[3] / c, np.where(F[6] > 0, np.nan, F[4])]
        rows = [[_finite(r) for r in a.tolist()] for a in cols]
        kd = _finite(np.where(B[2] > 0, B[1], np.nan).tolist())
        vr = _finite(np.where(B[4] > 0, B[3], np.nan).tolist())
        out = {}
        for w, name in enumerate(self.names):
            n_samples = int(cnt[w])
            if n_samples == 0:
                nan = [None] * F.shape[2]
                out[name] = {"n_samples": 0, "rmse_e": nan, "peak_e": nan, "rmse_tau": nan,
                             "mean_tau": nan, "peak_tau": nan, "min_kd_eig": None,
                             "max_V_rise": None}
                continue
            out[name] = {
                "n_samples": n_samples, "rmse_e": rows[0][w], "peak_e": rows[1][w],
                "rmse_tau": rows[2][w], "mean_tau": rows[3][w], "peak_tau": rows[4][w],
                "min_kd_eig": kd[w], "max_V_rise": vr[w]}
        return out
