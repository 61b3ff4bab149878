r"""Vectorised evaluation and rigorous derivative bounds of :class:`tvic.profiles.Signal`.

A signal is, on segment ``i`` (``(b_{i-1}, b_i]``),

.. math::

    x_c(t) = \sum_k p_{i,c,k} u^k + \sum_j A_{i,c,j} \sin(\omega_{i,c,j} t + \phi_{i,c,j}),
    \qquad u = t - o_i .

The certificates need, on a *chosen* segment (so that both one-sided limits at a
breakpoint can be examined), the value and derivatives of order ``m`` at many times, and a
bound on ``|x_c^{(m)}|`` over short intervals ``[t_a, t_b]``:

- polynomial part: exact Taylor expansion at the centre ``c`` of the interval,
  :math:`|p^{(m)}(u)| \le \sum_{j \ge 0} |p^{(m+j)}(c)| (h/2)^j / j!` (finite, exact in exact
  arithmetic, tight as ``h -> 0``);
- sinusoids: :math:`|A\omega^m \sin(\omega t + \phi + m\pi/2)| \le |A\omega^m|
  \min(1, |\sin(\omega c + \phi + m\pi/2)| + |\omega| h/2)` (``|sin x - sin y| <= |x - y|``).

These are read from the public arrays of a :class:`~tvic.profiles.Signal`; the compiled
evaluator used by the simulator is :func:`tvic.profiles.signal_eval` (the tests compare the
two).
"""
from __future__ import annotations

from math import factorial

import numpy as np


def segment_of(sig, t: float) -> int:
    """Index of the segment holding ``t`` (segments are closed on the right)."""
    return int(np.sum(sig.breaks < t))


def _falling(k: np.ndarray, m: int) -> np.ndarray:
    """``k (k-1) ... (k-m+1)`` elementwise (0 where k < m)."""
    out = np.ones_like(k, dtype=float)
    for r in range(m):
        out = out * (k - r)
    return np.where(k >= m, out, 0.0)


def _poly_deriv_coeffs(P: np.ndarray, m: int) -> np.ndarray:
    """Coefficients (lowest first) of the m-th derivative of polynomials ``P`` (..., d)."""
    d = P.shape[-1]
    if m >= d:
        return np.zeros(P.shape[:-1] + (1,))
    k = np.arange(m, d)
    return P[..., m:] * _falling(k, m)


def _horner(C: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate polynomials ``C`` (m, n_ch, d) at ``u`` (m,), result (m, n_ch)."""
    out = np.zeros(C.shape[:2])
    for k in range(C.shape[-1] - 1, -1, -1):
        out = out * u[:, None] + C[:, :, k]
    return out


def _segs(seg, m):
    return np.broadcast_to(np.asarray(seg, dtype=np.int64), (m,))


def eval_segment(sig, seg, t: np.ndarray, order: int) -> np.ndarray:
    """Derivative of order ``order`` of the formula of segment ``seg`` (an int, or one index
    per time) at times ``t``.

    Returns shape ``(len(t), n_channels)``. The formula is used even outside the segment
    (one-sided limits at the breakpoints).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    sg = _segs(seg, t.size)
    u = t - sig.origins[sg]
    out = _horner(_poly_deriv_coeffs(sig.poly[sg], order), u)
    S = sig.sins[sg]  # (m, n_ch, n_sin, 3)
    amp, w, ph = S[..., 0], S[..., 1], S[..., 2]
    if np.any(amp != 0.0):
        arg = w * t[:, None, None] + ph + order * np.pi / 2
        out = out + np.sum(amp * w ** order * np.sin(arg), axis=2)
    return out


def bound_segment(sig, seg, ta: np.ndarray, tb: np.ndarray, order: int) -> np.ndarray:
    """Rigorous bound of ``|x^{(order)}(t)|`` on each ``[ta[k], tb[k]]`` using the formula of
    segment ``seg`` (int or per interval); shape ``(len(ta), n_channels)``."""
    ta = np.asarray(ta, dtype=float).reshape(-1)
    tb = np.asarray(tb, dtype=float).reshape(-1)
    sg = _segs(seg, ta.size)
    c = 0.5 * (ta + tb)
    r = 0.5 * (tb - ta)
    P = sig.poly[sg]
    d = P.shape[-1]
    u = c - sig.origins[sg]
    out = np.zeros(P.shape[:2])
    for j in range(0, max(d - order, 0)):
        dj = _horner(_poly_deriv_coeffs(P, order + j), u)
        out += np.abs(dj) * (r ** j / factorial(j))[:, None]
    S = sig.sins[sg]
    amp, w, ph = S[..., 0], S[..., 1], S[..., 2]
    if np.any(amp != 0.0):
        arg = w * c[:, None, None] + ph + order * np.pi / 2
        local = np.abs(np.sin(arg)) + np.abs(w) * r[:, None, None]
        out += np.sum(np.abs(amp * w ** order) * np.minimum(1.0, local), axis=2)
    return out


class MatrixSchedule:
    """A square matrix schedule ``X(t)`` of shape (n, n) from a Profile, a constant array, or
    any object with ``evaluate(t) -> (value, first, second derivative)`` (no bounds then).

    Attributes
    ----------
    bounded : bool
        True when rigorous derivative bounds are available (tvic Profiles and constants).
    breaks : ndarray
        Breakpoints where the value or a derivative may jump.
    """

    def __init__(self, name: str, value, n: int):
        from .. import _validate as V
        from ..errors import ValidationError
        from ..profiles import Constant, Profile

        self.name = name
        self.obj = None
        if isinstance(value, Profile):
            if tuple(value.shape) != (n, n):
                raise ValidationError(name, f"a profile of shape ({n}, {n})", f"shape {value.shape}")
            self.sig = value.signal
            self._check_finite(name, self.sig)
        elif hasattr(value, "evaluate") and callable(value.evaluate):
            self.sig = None
            self.obj = value
        else:
            a = V.array(name, value, (n, n))
            self.sig = Constant(a).signal
        self.n = n

    @staticmethod
    def _check_finite(name, sig):
        from ..errors import ValidationError

        for arr in (sig.poly, sig.sins, sig.origins):
            if not np.all(np.isfinite(arr)):
                raise ValidationError(name, "a profile with finite coefficients", arr)

    @property
    def bounded(self) -> bool:
        return self.sig is not None

    @property
    def breaks(self) -> np.ndarray:
        return self.sig.breaks if self.sig is not None else np.zeros(0)

    def segment(self, t: float) -> int:
        return segment_of(self.sig, t) if self.sig is not None else 0

    def segments(self, t) -> np.ndarray:
        """Segment index of each time (closed on the right)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if self.sig is None:
            return np.zeros(t.size, dtype=np.int64)
        return np.searchsorted(self.sig.breaks, t, side="left").astype(np.int64)

    def eval(self, seg: int, t: np.ndarray, order: int) -> np.ndarray:
        """``X^{(order)}`` at times ``t`` on segment ``seg``; shape (m, n, n)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if self.sig is not None:
            return eval_segment(self.sig, seg, t, order).reshape(t.size, self.n, self.n)
        out = np.empty((t.size, self.n, self.n))
        if order > 2:
            raise ValueError("order > 2 not available")  # pragma: no cover - internal
        for k, tk in enumerate(t):
            vals = self.obj.evaluate(float(tk))
            out[k] = np.asarray(vals[order], dtype=float).reshape(self.n, self.n)
        return out

    def jump(self, b) -> np.ndarray:
        """``X(b+) - X(b-)`` at each time of ``b`` (zero where X is continuous); (m, n, n)."""
        b = np.asarray(b, dtype=float).reshape(-1)
        if self.sig is None:
            return np.zeros((b.size, self.n, self.n))
        j = self.segments(b)
        jr = j + np.isin(b, self.sig.breaks)
        return self.eval(jr, b, 0) - self.eval(j, b, 0)

    def bound(self, seg: int, ta, tb, order: int) -> np.ndarray | None:
        """Entrywise bound of ``|X^{(order)}|`` on each interval, (m, n, n); None if unbounded."""
        if self.sig is None:
            return None
        ta = np.asarray(ta, dtype=float).reshape(-1)
        return bound_segment(self.sig, seg, ta, tb, order).reshape(ta.size, self.n, self.n)


def pieces_of(t0: float, t1: float, *breaks_arrays) -> list[tuple[float, float]]:
    """Split ``[t0, t1]`` at the union of the breakpoints strictly inside it."""
    bps = np.unique(np.concatenate([np.asarray(b, dtype=float).reshape(-1)
                                    for b in breaks_arrays] + [np.zeros(0)]))
    bps = bps[(bps > t0) & (bps < t1)]
    edges = np.concatenate(([t0], bps, [t1]))
    return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])]
