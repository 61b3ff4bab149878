r"""Certified minimisation of a Lipschitz function of time by branch and bound.

The certificates need ``inf_{t in [t0, t1]} f(t)`` with ``f(t) = lambda_min(A(t))`` (the
smallest eigenvalue of the symmetric part of a matrix function), valid for the whole
interval, not only at samples. By Weyl's inequality

.. math::

    |\lambda_{\min}(A(t)) - \lambda_{\min}(A(s))| \le \|A(t) - A(s)\|_2
    \le \sup_{[s,t]} \|A'\|_2\, |t - s| ,

so on ``[t_a, t_b]`` (length ``h``) with a bound ``L >= sup ||A'||_2`` there,

.. math::

    \min_{[t_a, t_b]} f \ \ge\ \tfrac12 (f(t_a) + f(t_b) - L h)

(the two Lipschitz cones from the ends meet at the lowest point). The engine samples an
initial grid, then repeatedly bisects every interval whose lower bound is below
``best - tol`` (``best``: the smallest sampled value), or below zero while every sample is
positive (the sign is not decided yet), until no interval qualifies or the evaluation
budget is spent. At the end ``[lower, best]`` brackets the infimum; ``lower > 0`` is a
certificate that ``f > 0`` on the whole interval, ``best < 0`` exhibits a violation.

Floating point: each lower bound is reduced by ``8 n eps ||A||`` (``scale`` from the
evaluator), the accuracy of a symmetric eigenvalue computation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = np.finfo(float).eps


@dataclass
class MinResult:
    """Outcome of :func:`certified_min`.

    Attributes
    ----------
    t, f : ndarray
        Every sampled time (sorted within each piece, pieces in order) and the value there.
    best, t_best : float
        Smallest sampled value and its time (an upper bound on the infimum).
    lower : float
        Certified lower bound on the infimum (``-inf`` when no bound is available).
    complete : bool
        True when the bracket ``[lower, best]`` reached the tolerance (or the sign was
        decided) within the budget.
    bounded : bool
        False when the evaluator gave no Lipschitz bound (samples only).
    evals : int
        Number of evaluations of ``f``.
    """

    t: np.ndarray
    f: np.ndarray
    best: float
    t_best: float
    lower: float
    complete: bool
    bounded: bool
    evals: int


def _initial_grid(pieces, n_init):
    a = np.array([p[0] for p in pieces], dtype=float)
    b = np.array([p[1] for p in pieces], dtype=float)
    total = float(np.sum(b - a)) or 1.0
    m = np.where(b > a, np.maximum(2, np.ceil(n_init * (b - a) / total).astype(np.int64) + 1), 1)
    pid = np.repeat(np.arange(a.size), m)
    start = np.cumsum(m) - m
    k = np.arange(pid.size) - start[pid]
    frac = np.where(m[pid] > 1, k / np.maximum(m[pid] - 1, 1), 0.0)
    t = a[pid] + frac * (b - a)[pid]
    last = start + m - 1
    t[last] = b  # exact end points
    return t, pid, m


def certified_min(pieces, evaluate, lipschitz, *, n_init: int = 400, tol: float | None = None,
                  rtol: float = 1e-6, max_evals: int = 200_000, decide_sign: bool = True,
                  dim: int = 1) -> MinResult:
    """Minimise ``f`` over the union of closed pieces with a certified lower bound.

    Parameters
    ----------
    pieces : list of (a, b)
        Closed intervals; the callbacks receive the piece index of every time, so that
        they can use the formula that holds on that piece (one-sided limits at breakpoints).
    evaluate : callable ``(piece, t) -> (f, scale)``
        Values (m,) at times (m,) on pieces (m,) and a magnitude (m,) of the matrices (for
        rounding).
    lipschitz : callable ``(piece, ta, tb) -> L`` or None
        Bounds (m,) of ``|f'|`` on each interval; None (or returning None): samples only.
    tol : float, optional
        Absolute accuracy of the bracket; default ``rtol * max(1, max |f| on the grid)``.
    decide_sign : bool
        Also refine while ``lower <= 0 < best``.
    dim : int
        Matrix size (rounding slack ``8 dim eps scale``).
    """
    T, P, sizes = _initial_grid(pieces, n_init)
    F, S = evaluate(P, T)
    evals = T.size
    inner = np.ones(T.size, dtype=bool)
    ends = np.cumsum(sizes) - 1
    inner[ends] = False  # an interval starts at every sample but the last of its piece
    ia = np.flatnonzero(inner)
    ta, tb, fa, fb, sa, sb, pid = T[ia], T[ia + 1], F[ia], F[ia + 1], S[ia], S[ia + 1], P[ia]
    if tol is None:
        tol = rtol * max(1.0, float(np.max(np.abs(F))))
    bounded = lipschitz is not None
    if ta.size == 0:  # every piece is a point
        i = int(np.argmin(F))
        return MinResult(T, F, float(F[i]), float(T[i]), float(F[i]) if bounded else -np.inf,
                         True, bounded, evals)
    if bounded:
        L = lipschitz(pid, ta, tb)
        bounded = L is not None
    if not bounded:
        i = int(np.argmin(F))
        return MinResult(T, F, float(F[i]), float(T[i]), -np.inf, False, False, evals)

    span = max(float(T.max() - T.min()), 1.0)
    min_width = 64 * EPS * span
    complete = False
    while True:
        h = tb - ta
        slack = 8 * dim * EPS * (np.maximum(sa, sb) + 1.0)
        lb = np.minimum(0.5 * (fa + fb - L * h), np.minimum(fa, fb)) - slack
        best = float(F.min())
        split = lb < best - tol
        if decide_sign and best > 0:
            split |= lb <= 0
        split &= h > min_width
        if not np.any(split):
            complete = True
            break
        n_new = int(np.count_nonzero(split))
        if evals + n_new > max_evals:
            break
        tm = 0.5 * (ta[split] + tb[split])
        pm = pid[split]
        fm, sm = evaluate(pm, tm)
        evals += n_new
        T = np.concatenate([T, tm]); F = np.concatenate([F, fm]); P = np.concatenate([P, pm])
        keep = ~split
        lt, rt = ta[split], tb[split]
        ta = np.concatenate([ta[keep], lt, tm]); tb = np.concatenate([tb[keep], tm, rt])
        fa = np.concatenate([fa[keep], fa[split], fm]); fb = np.concatenate([fb[keep], fm, fb[split]])
        sa = np.concatenate([sa[keep], sa[split], sm]); sb = np.concatenate([sb[keep], sm, sb[split]])
        Lnew = lipschitz(np.concatenate([pm, pm]), np.concatenate([lt, tm]), np.concatenate([tm, rt]))
        L = np.concatenate([L[keep], Lnew])
        pid = np.concatenate([pid[keep], pm, pm])
    h = tb - ta
    slack = 8 * dim * EPS * (np.maximum(sa, sb) + 1.0)
    lb = np.minimum(0.5 * (fa + fb - L * h), np.minimum(fa, fb)) - slack
    order = np.lexsort((T, P))
    T, F = T[order], F[order]
    i = int(np.argmin(F))
    return MinResult(T, F, float(F[i]), float(T[i]), float(lb.min()), complete, True, evals)
