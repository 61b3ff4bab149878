r"""Time profiles with exact derivatives and declared breakpoints.

Every profile (stiffness :math:`K(t)`, damping :math:`D(t)`, desired trajectory
:math:`q_d(t)`, external load :math:`\tau_e(t)`) compiles to one representation, a
:class:`Signal`: a piecewise sum of a polynomial in local time and sinusoids in global
time,

.. math::

    x_c(t) = \sum_k p_{i,c,k} (t - o_i)^k + \sum_j A_{i,c,j} \sin(\omega_{i,c,j} t + \phi_{i,c,j}),
    \qquad t \in (b_{i-1}, b_i],

with segments closed on the right, as the paper writes its cases (``t <= 6 s``,
``10 < t <= 14 s``). Value, first and second derivatives are exact, the breakpoints are
declared (solvers and other plants split steps there), and the first derivative has a
rigorous bound on any interval (:meth:`Signal.derivative_bound`), which the stability
certificates use to cover the time between samples.

One evaluator (:func:`signal_eval`, compiled) serves the compiled loop and plain Python.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple, Sequence

import numpy as np

from . import _validate as V
from .errors import ValidationError

__all__ = [
    "Signal", "Profile", "Constant", "Sinusoid", "PiecewiseLinear", "MinimumJerk",
    "Piecewise", "Step", "Diagonal", "SignalArrays", "signal_eval",
]


_EVAL = None


def compiled_signal_eval():
    """The compiled evaluator (:func:`tvic._signal_kernel.signal_eval`), imported lazily so
    that ``import tvic.profiles`` does not load numba."""
    global _EVAL
    if _EVAL is None:
        from ._signal_kernel import signal_eval as f

        _EVAL = f
    return _EVAL


def signal_eval(t, breaks, origins, poly, sins, val, d1, d2):
    """Evaluate a signal's arrays (:meth:`Signal.arrays`, a :class:`SignalArrays`) at ``t``
    into ``val``, ``d1``, ``d2`` (compiled)."""
    compiled_signal_eval()(t, breaks, origins, poly, sins, val, d1, d2)


class SignalArrays(NamedTuple):
    """The arrays of a :class:`Signal` as the compiled evaluator
    (:func:`tvic._signal_kernel.signal_eval`) takes them: ``breaks``, ``origins`` and
    ``poly`` as in :class:`Signal`; ``sins`` shape (n_seg, n_ch, n_sin, 5), each sinusoid's
    ``(amplitude, omega [rad/s], phase [rad], cos(phase), sin(phase))``, so that the
    sinusoids of one frequency share one sine and cosine of ``omega t`` (rotated by their
    phases)."""

    breaks: np.ndarray
    origins: np.ndarray
    poly: np.ndarray
    sins: np.ndarray


@dataclass(frozen=True, eq=False)
class Signal:
    """Compiled piecewise representation of a profile (see module docstring).

    Attributes
    ----------
    breaks : ndarray, shape (n_seg - 1,)
        Increasing breakpoints [s]; segment ``i`` is ``(breaks[i-1], breaks[i]]``.
    origins : ndarray, shape (n_seg,)
        Local-time origin of each segment's polynomial [s].
    poly : ndarray, shape (n_seg, n_ch, deg + 1)
        Polynomial coefficients in local time, lowest order first.
    sins : ndarray, shape (n_seg, n_ch, n_sin, 3)
        ``(amplitude, omega [rad/s], phase [rad])`` of the sinusoids in global time.
    shape : tuple
        Shape of one value (``(n,)`` for vectors, ``(n, n)`` for matrices).
    """

    breaks: np.ndarray
    origins: np.ndarray
    poly: np.ndarray
    sins: np.ndarray
    shape: tuple

    @property
    def n_channels(self) -> int:
        return int(self.poly.shape[1])

    def arrays(self) -> SignalArrays:
        """The four arrays in the order the compiled evaluator takes them (its ``sins``
        with the cosine and sine of each phase appended: :class:`SignalArrays`)."""
        return self._arrays

    @cached_property
    def _arrays(self) -> SignalArrays:
        S = self.sins
        rot = np.zeros(S.shape[:3] + (5,))
        rot[..., :3] = S
        rot[..., 3] = np.cos(S[..., 2])
        rot[..., 4] = np.sin(S[..., 2])
        return SignalArrays(self.breaks, self.origins, self.poly, rot)

    def evaluate(self, t: float):
        """Value, first and second time derivative at ``t``, each of ``self.shape``."""
        n = self.poly.shape[1]
        v, d1, d2 = np.empty(n), np.empty(n), np.empty(n)
        (_EVAL or compiled_signal_eval())(float(t), *self.arrays(), v, d1, d2)
        if len(self.shape) == 1:
            return v, d1, d2
        return v.reshape(self.shape), d1.reshape(self.shape), d2.reshape(self.shape)


    def segments(self, t0: float, t1: float):
        """Indices of the segments that intersect ``[t0, t1]``."""
        lo = int(np.sum(self.breaks < t0))
        hi = int(np.sum(self.breaks < t1))
        return range(lo, hi + 1)

    def derivative_bound(self, t0: float, t1: float) -> np.ndarray:
        """Channel-wise bound on ``|x'(t)|`` over ``[t0, t1]`` (rigorous, possibly loose).

        The polynomial part is bounded term by term on the segment's local-time interval;
        each sinusoid contributes ``|A omega|``.
        """
        bound = np.zeros(self.n_channels)
        edges = np.concatenate(([-np.inf], self.breaks, [np.inf]))
        for i in self.segments(t0, t1):
            a = max(t0, edges[i]) - self.origins[i]
            b = min(t1, edges[i + 1]) - self.origins[i]
            r = max(abs(a), abs(b))
            k = np.arange(self.poly.shape[2])
            pd = np.abs(self.poly[i, :, 1:]) * k[1:] * r ** (k[1:] - 1) if self.poly.shape[2] > 1 \
                else np.zeros((self.n_channels, 0))
            s = np.abs(self.sins[i, :, :, 0] * self.sins[i, :, :, 1]).sum(axis=1)
            bound = np.maximum(bound, pd.sum(axis=1) + s)
        return bound.reshape(self.shape)


def _make_signal(pieces, shape) -> Signal:
    """Build a :class:`Signal` from ``[(right_break, origin, poly (n_ch, d), sins (n_ch, m, 3))]``.

    The last piece's right break must be ``inf``.
    """
    deg = max(p[2].shape[1] for p in pieces)
    nsin = max(p[3].shape[1] for p in pieces)
    nch = pieces[0][2].shape[0]
    n = len(pieces)
    poly = np.zeros((n, nch, max(deg, 1)))
    sins = np.zeros((n, nch, max(nsin, 1), 3))
    for i, (_, _, p, s) in enumerate(pieces):
        poly[i, :, : p.shape[1]] = p
        sins[i, :, : s.shape[1], :] = s
    breaks = np.array([p[0] for p in pieces[:-1]], dtype=float)
    origins = np.array([p[1] for p in pieces], dtype=float)
    return Signal(np.ascontiguousarray(breaks), np.ascontiguousarray(origins),
                  np.ascontiguousarray(poly), np.ascontiguousarray(sins), tuple(shape))


class Profile:
    """Base class of all profiles. Subclasses are frozen dataclasses that define
    :meth:`_build_signal`; evaluation goes through their :class:`Signal`."""

    def _build_signal(self) -> Signal:  # pragma: no cover - abstract
        raise NotImplementedError

    @cached_property
    def signal(self) -> Signal:
        return self._build_signal()

    @property
    def shape(self) -> tuple:
        return self.signal.shape

    @property
    def breakpoints(self) -> np.ndarray:
        """Times [s] where the profile or one of its derivatives may jump."""
        return self.signal.breaks.copy()

    def __call__(self, t: float) -> np.ndarray:
        return self.signal.evaluate(t)[0]

    def derivative(self, t: float) -> np.ndarray:
        return self.signal.evaluate(t)[1]

    def evaluate(self, t: float):
        """``(value, first derivative, second derivative)`` at ``t``."""
        return self.signal.evaluate(t)

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Values on a time grid, shape ``(len(t),) + shape`` (one compiled loop)."""
        from ._signal_kernel import signal_eval_grid

        ts = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=float)).ravel())
        sig = self.signal
        nch = sig.n_channels
        vals = np.empty((ts.size, nch))
        signal_eval_grid(ts, *sig.arrays(), vals, np.empty(nch), np.empty(nch))
        return vals.reshape((ts.size,) + tuple(self.shape))


def _vec(name, value):
    a = V.array(name, value)
    if a.ndim == 0:
        a = a.reshape(1)
    return a


@dataclass(frozen=True, eq=False)
class Constant(Profile):
    """A constant value of any shape (vector, or matrix such as K or D)."""

    value: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "value", _vec("value", self.value))

    def _build_signal(self):
        v = self.value.reshape(-1, 1)
        return _make_signal([(np.inf, 0.0, v, np.zeros((v.shape[0], 0, 3)))], self.value.shape)


@dataclass(frozen=True, eq=False)
class Sinusoid(Profile):
    r"""``offset + amplitude * sin(omega t + phase)`` per channel.

    Parameters
    ----------
    offset, amplitude, phase : array_like, shape (n,)
        Units of the quantity, and [rad] for the phase.
    omega : float or array_like
        Angular frequency [rad/s].
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray = 0.0

    def __post_init__(self):
        off = _vec("offset", self.offset)
        n = off.size
        object.__setattr__(self, "offset", off)
        for nm in ("amplitude", "omega", "phase"):
            a = _vec(nm, getattr(self, nm))
            if a.size == 1:
                a = np.full(n, a[0])
            if a.shape != (n,):
                raise ValidationError(nm, f"a scalar or shape ({n},)", f"shape {a.shape}")
            object.__setattr__(self, nm, a)

    def _build_signal(self):
        s = np.stack([self.amplitude, self.omega, self.phase], axis=1)[:, None, :]
        return _make_signal([(np.inf, 0.0, self.offset.reshape(-1, 1), s)], self.offset.shape)


@dataclass(frozen=True, eq=False)
class PiecewiseLinear(Profile):
    """Linear interpolation through waypoints, held constant outside them.

    Parameters
    ----------
    times : array_like, shape (m,)
        Strictly increasing waypoint times [s].
    values : array_like, shape (m,) + value_shape
        Values at the waypoints. The first derivative jumps at each waypoint (declared
        as breakpoints); it is bounded, so the rate condition of (3) can be certified.
    """

    times: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        t = V.array("times", self.times, (None,))
        v = V.array("values", self.values)
        if t.size < 1 or v.shape[0] != t.size:
            raise ValidationError("values", f"first dimension {t.size} (one value per time)",
                                  f"shape {v.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValidationError("times", "strictly increasing times", t)
        _finite_rates(t, v, 1)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)

    def _build_signal(self):
        t, v = self.times, self.values.reshape(self.times.size, -1)
        z = np.zeros((v.shape[1], 0, 3))
        pieces = [(t[0], t[0], v[0][:, None], z)]
        for i in range(t.size - 1):
            slope = (v[i + 1] - v[i]) / (t[i + 1] - t[i])
            pieces.append((t[i + 1], t[i], np.stack([v[i], slope], axis=1), z))
        pieces.append((np.inf, t[-1], v[-1][:, None], z))
        return _make_signal(pieces, self.values.shape[1:])


def _finite_rates(t, v, power: int, factor: float = 1.0):
    """Refuse waypoints so close for their change of value that the interpolation's
    coefficients ``factor |v_{i+1} - v_i| / (t_{i+1} - t_i)^power`` overflow."""
    if t.size < 2:
        return
    dv = np.abs(np.diff(v.reshape(t.size, -1), axis=0)).max(axis=1)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        rate = factor * dv / np.diff(t) ** power
    if not np.all(np.isfinite(rate)):
        i = int(np.argmin(np.isfinite(rate)))
        raise ValidationError("times", "waypoints far enough apart that the interpolation is "
                              f"finite (|dv| / dt^{power} overflows between t = {t[i]!r} and "
                              f"{t[i + 1]!r} s)", t)


@dataclass(frozen=True, eq=False)
class MinimumJerk(Profile):
    """Rest-to-rest minimum-jerk (quintic) motion through waypoints.

    Between consecutive waypoints ``x(t) = x_i + (x_{i+1} - x_i)(10 u^3 - 15 u^4 + 6 u^5)``,
    ``u = (t - t_i) / (t_{i+1} - t_i)``: velocity and acceleration are zero at every
    waypoint, so the profile is C2 and its breakpoints only mark the change of formula.
    """

    times: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        PiecewiseLinear.__post_init__(self)  # same checks
        _finite_rates(self.times, self.values, 5, factor=15.0)

    def _build_signal(self):
        t, v = self.times, self.values.reshape(self.times.size, -1)
        z = np.zeros((v.shape[1], 0, 3))
        pieces = [(t[0], t[0], v[0][:, None], z)]
        for i in range(t.size - 1):
            T = t[i + 1] - t[i]
            dx = v[i + 1] - v[i]
            c = np.zeros((v.shape[1], 6))
            c[:, 0] = v[i]
            c[:, 3] = 10 * dx / T**3
            c[:, 4] = -15 * dx / T**4
            c[:, 5] = 6 * dx / T**5
            pieces.append((t[i + 1], t[i], c, z))
        pieces.append((np.inf, t[-1], v[-1][:, None], z))
        return _make_signal(pieces, self.values.shape[1:])


@dataclass(frozen=True, eq=False)
class Piecewise(Profile):
    """Profiles joined in time: ``pieces[i]`` holds on ``(ends[i-1], ends[i]]``.

    Parameters
    ----------
    ends : sequence of float, length len(pieces) - 1
        Increasing switching times [s]; the last piece holds for ever.
    pieces : sequence of Profile
        Profiles of one common shape.
    """

    ends: tuple
    pieces: tuple

    def __post_init__(self):
        ends = tuple(float(V.scalar(f"ends[{i}]", e)) for i, e in enumerate(self.ends))
        pieces = tuple(self.pieces)
        if len(pieces) != len(ends) + 1:
            raise ValidationError("pieces", f"{len(ends) + 1} profiles (one more than ends)",
                                  len(pieces))
        if any(b <= a for a, b in zip(ends, ends[1:])):
            raise ValidationError("ends", "strictly increasing times", ends)
        for i, p in enumerate(pieces):
            if not isinstance(p, Profile):
                raise ValidationError(f"pieces[{i}]", "a Profile", p)
            if p.shape != pieces[0].shape:
                raise ValidationError(f"pieces[{i}]", f"shape {pieces[0].shape}", p.shape)
        object.__setattr__(self, "ends", ends)
        object.__setattr__(self, "pieces", pieces)

    def _build_signal(self):
        bounds = (-np.inf,) + self.ends + (np.inf,)
        out = []
        for i, prof in enumerate(self.pieces):
            lo, hi = bounds[i], bounds[i + 1]
            s = prof.signal
            edges = np.concatenate(([-np.inf], s.breaks, [np.inf]))
            for j in range(s.origins.size):
                if edges[j] < hi and edges[j + 1] > lo:
                    out.append((min(edges[j + 1], hi), s.origins[j], s.poly[j], s.sins[j]))
        return _make_signal(out, self.pieces[0].shape)


def Step(value, t_on: float, t_off: float = np.inf) -> Piecewise:
    """``value`` on ``(t_on, t_off]``, zero elsewhere (a load switched on and off).

    ``t_on`` is a finite time [s]; ``t_off`` a finite time > ``t_on``, or ``+inf`` (stays on).
    """
    v = _vec("value", value)
    t_on = V.scalar("t_on", t_on)
    if isinstance(t_off, (float, np.floating)) and t_off == np.inf:
        t_off = np.inf
    else:
        t_off = V.scalar("t_off", t_off)  # refuses -inf and NaN
        if not t_off > t_on:
            raise ValidationError("t_off", f"a time > t_on = {t_on} [s]", t_off)
    zero = Constant(np.zeros_like(v))
    if np.isinf(t_off):
        return Piecewise((t_on,), (zero, Constant(v)))
    return Piecewise((t_on, t_off), (zero, Constant(v), zero))


@dataclass(frozen=True, eq=False)
class Diagonal(Profile):
    """A diagonal matrix profile ``diag(p(t))`` from a vector profile ``p``."""

    diagonal: Profile

    def __post_init__(self):
        if not isinstance(self.diagonal, Profile):
            raise ValidationError("diagonal", "a vector Profile", self.diagonal)
        if len(self.diagonal.shape) != 1:
            raise ValidationError("diagonal", "a vector profile", f"shape {self.diagonal.shape}")

    def _build_signal(self):
        s = self.diagonal.signal
        if len(s.shape) != 1:
            raise ValidationError("diagonal", "a vector profile", s.shape)
        n = s.shape[0]
        nseg, _, deg = s.poly.shape
        poly = np.zeros((nseg, n * n, deg))
        sins = np.zeros((nseg, n * n, s.sins.shape[2], 3))
        for i in range(n):
            poly[:, i * n + i] = s.poly[:, i]
            sins[:, i * n + i] = s.sins[:, i]
        return Signal(s.breaks, s.origins, poly, sins, (n, n))


def as_profile(name: str, value, shape: Sequence[int] | None = None) -> Profile:
    """Accept a Profile or a constant array; check the value shape."""
    p = value if isinstance(value, Profile) else Constant(value)
    if shape is not None and tuple(p.shape) != tuple(shape):
        raise ValidationError(name, f"a profile of shape {tuple(shape)}", f"shape {p.shape}")
    return p
