r"""The sensing and actuation chain between the plant and the controller (SPEC section 6).

Elements, each a frozen dataclass set from Python or a scenario file (``[[chain]]``
tables, :data:`CHAIN_ELEMENTS`), compiled into one constants record and one state record
per run:

- sensing, applied to the true state at every control tick, in this order:
  :class:`GaussianNoise` (``y = (q + n_q, dq + n_dq)``, independent Gaussian per joint and
  tick from a seeded generator of the run's own), :class:`Quantization` (q rounded to the
  encoder resolution; dq as measured or from differences of the quantised q);
- actuation, applied to the commanded torque at every tick, in this order (SPEC section 6:
  controller -> rate limit -> saturation -> drop/hold; the delay is the transport delay of
  the command and acts first): :class:`Delay` (the torque computed at t_k acts from
  t_(k+n); before that the initial torque, zero, acts), :class:`RateLimit`
  (``|tau_k - tau_(k-1)| <= r T`` per joint, starting from zero), :class:`Saturation`
  (``|tau_k,i| <= tau_max,i``), :class:`PacketDrop` (a dropped packet holds the last applied
  torque; more than ``max_burst`` consecutive drops stop the run, naming the time and the
  count).

Each element counts the ticks at which it changed the signal, with the first and last time
(:attr:`tvic.simulation.SimulationResult.chain`). Under continuous control (the controller
at every RK4 stage) only :class:`Saturation` applies, as a static map at every stage; the
other elements need ticks (``control="sampled"``).

Random numbers: SplitMix64 (Steele, Lea and Flood 2014) with its state in the run's
workspace, so a run repeats exactly with its seeds, in any thread.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from .._nb import inline_kernel
from .._static import static
from ..errors import ArgumentTypeError, ValidationError

__all__ = ["GaussianNoise", "Quantization", "Delay", "RateLimit", "Saturation", "PacketDrop",
           "Chain", "CHAIN_ELEMENTS", "ELEMENT_NAMES"]

#: Element indices in the counters (and the order in which they act).
NOISE, QUANT, DELAY, RATE, SAT, DROP = range(6)
ELEMENT_NAMES = ("noise", "quantization", "delay", "rate_limit", "saturation", "packet_drop")


def _per_joint(name, value, n, *, positive=True):
    a = np.atleast_1d(V.array(name, value, nonneg=True))
    if a.ndim != 1 or a.size not in (1, n):
        raise ValidationError(name, f"a number or {n} numbers (one per joint)", value)
    if positive and np.any(a <= 0):
        raise ValidationError(name, "numbers > 0", value)
    # a writable copy: a read-only array is another numba type, and the loop would be
    # compiled again for it
    return np.array(np.broadcast_to(a, (n,)), dtype=float)


def _seed(value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < 2**63:
        raise ValidationError("seed", "an integer in [0, 2**63)", value)
    return int(value)


@dataclass(frozen=True)
class GaussianNoise:
    """Measurement noise ``y = (q + n_q, dq + n_dq)``, ``n ~ N(0, std^2)`` per joint and tick.

    Parameters
    ----------
    q_std : float or array, shape (n,)
        Standard deviation of the position noise [rad], >= 0.
    dq_std : float or array, shape (n,)
        Standard deviation of the velocity noise [rad/s], >= 0.
    seed : int
        Seed of the element's generator; the same seed gives the same run.
    """

    q_std: object = 0.0
    dq_std: object = 0.0
    seed: int = 0
    kind = "noise"

    def __post_init__(self):
        V.array("q_std", self.q_std, nonneg=True)
        V.array("dq_std", self.dq_std, nonneg=True)
        _seed(self.seed)


@dataclass(frozen=True)
class Quantization:
    """Encoder quantisation: q rounded to a multiple of ``resolution`` [rad].

    Parameters
    ----------
    resolution : float or array, shape (n,)
        Encoder resolution [rad] (for instance ``2 pi / 2**19``), > 0.
    velocity : {"measured", "difference"}
        dq as measured, or the difference of consecutive quantised q over the control
        period (the first tick uses the measured dq).
    """

    resolution: object = 2 * np.pi / 2**19
    velocity: str = "measured"
    kind = "quantization"

    def __post_init__(self):
        V.array("resolution", self.resolution, nonneg=True)
        if self.velocity not in ("measured", "difference"):
            raise ValidationError("velocity", "'measured' or 'difference'", self.velocity)


@dataclass(frozen=True)
class Delay:
    """Transport delay of the command: the torque computed at tick k acts from tick k + n.

    Parameters
    ----------
    periods : int
        n >= 1 control periods; before the first command arrives, zero torque acts.
    """

    periods: int = 1
    kind = "delay"

    def __post_init__(self):
        V.positive_int("periods", self.periods, minimum=1)
        if self.periods > 100_000:
            raise ValidationError("periods", "at most 100000 control periods", self.periods)


@dataclass(frozen=True)
class RateLimit:
    """Torque-rate limit ``|tau_k - tau_(k-1)| <= rate T`` per joint (libfranka enforces
    1000 Nm/s); the first command is limited against zero.

    Parameters
    ----------
    rate : float or array, shape (n,)
        Largest torque rate [Nm/s], > 0.
    """

    rate: object = 1000.0
    kind = "rate_limit"

    def __post_init__(self):
        V.array("rate", self.rate, nonneg=True)


@dataclass(frozen=True)
class Saturation:
    """Torque saturation ``|tau_i| <= limit_i``.

    Parameters
    ----------
    limit : float or array, shape (n,)
        Largest torque magnitude per joint [Nm], > 0 (URDF effort limits, for instance).
    """

    limit: object = 100.0
    kind = "saturation"

    def __post_init__(self):
        V.array("limit", self.limit, nonneg=True)


@dataclass(frozen=True)
class PacketDrop:
    """Dropped command packets: a dropped tick holds the last applied torque.

    Parameters
    ----------
    probability : float
        Chance that a tick's packet is dropped, in [0, 1) (independent per tick, seeded).
    bursts : sequence of (t_start, t_end)
        Windows [s] in which every packet is dropped (ticks with t_start <= t_k < t_end).
    max_burst : int
        The largest number of consecutive drops tolerated; one more stops the run with
        status "failed", naming the time and the count.
    seed : int
        Seed of the element's generator.
    """

    probability: float = 0.0
    bursts: tuple = ()
    max_burst: int = 10
    seed: int = 0
    kind = "packet_drop"

    def __post_init__(self):
        V.scalar("probability", self.probability, lo=0.0, hi=1.0)
        if not self.probability < 1.0:
            raise ValidationError("probability", "a number in [0, 1)", self.probability)
        b = np.asarray(V.array("bursts", np.reshape(np.asarray(self.bursts, dtype=float), (-1, 2))
                               if len(self.bursts) else np.zeros((0, 2)), (None, 2)))
        if np.any(b[:, 1] <= b[:, 0]) or np.any(b[:, 0] < 0):
            raise ValidationError("bursts", "windows (t_start, t_end) with 0 <= t_start < t_end",
                                  self.bursts)
        object.__setattr__(self, "bursts", tuple(map(tuple, b.tolist())))
        V.positive_int("max_burst", self.max_burst, minimum=0)
        _seed(self.seed)


#: Element types by the name scenario files use.
CHAIN_ELEMENTS = {c.kind: c for c in (GaussianNoise, Quantization, Delay, RateLimit, Saturation,
                                      PacketDrop)}
_ORDER = {"noise": NOISE, "quantization": QUANT, "delay": DELAY, "rate_limit": RATE,
          "saturation": SAT, "packet_drop": DROP}


class ChainConsts(NamedTuple):
    on: np.ndarray          #: bool (6,): which elements are present (static)
    q_std: np.ndarray
    dq_std: np.ndarray
    q_res: np.ndarray
    vel_diff: bool
    delay: int
    rate: np.ndarray        #: [Nm/s]
    limit: np.ndarray       #: [Nm]
    drop_p: float
    bursts: np.ndarray      #: (m, 2)
    max_burst: int
    period: float           #: control period T [s]

    #: fields that select code paths (:mod:`tvic._static`)
    STATIC = ("on",)


class ChainState(NamedTuple):
    rng: np.ndarray         #: uint64 (2,): noise and drop generator states
    q_prev: np.ndarray      #: last quantised q (difference velocity)
    ticks: np.ndarray       #: int64 (2,): ticks so far, consecutive drops
    ring: np.ndarray        #: (delay + 1, n) delay line
    prev: np.ndarray        #: rate limiter's last output
    last: np.ndarray        #: last applied torque (drop/hold)
    counts: np.ndarray      #: (6, 3): count, first time, last time per element
    u: np.ndarray           #: scratch (n,)


@dataclass(frozen=True)
class Chain:
    """An ordered set of chain elements (at most one of each type).

    Parameters
    ----------
    elements : sequence
        Instances of the element types above; they act in the fixed order of the module
        docstring whatever the order given.
    """

    elements: tuple = field(default_factory=tuple)

    def __post_init__(self):
        els = tuple(self.elements)
        seen = set()
        for e in els:
            if type(e) not in CHAIN_ELEMENTS.values():
                raise ValidationError("chain", f"elements of {sorted(CHAIN_ELEMENTS)}", e)
            if e.kind in seen:
                raise ValidationError("chain", f"at most one {e.kind} element", e.kind)
            seen.add(e.kind)
        object.__setattr__(self, "elements", tuple(sorted(els, key=lambda e: _ORDER[e.kind])))

    @classmethod
    def from_specs(cls, specs) -> "Chain":
        """From a list of mappings ``{"type": name, **fields}`` (scenario files)."""
        els = []
        for i, sp in enumerate(specs):
            sp = dict(sp)
            kind = sp.pop("type", None)
            if kind not in CHAIN_ELEMENTS:
                raise ValidationError(f"chain[{i}].type", f"one of {sorted(CHAIN_ELEMENTS)}", kind)
            etype = CHAIN_ELEMENTS[kind]
            unknown = sorted(set(sp) - set(etype.__dataclass_fields__))
            if unknown:
                raise ValidationError(f"chain[{i}]", f"the fields of {kind} "
                                      f"({sorted(etype.__dataclass_fields__)})", unknown)
            try:
                els.append(etype(**sp))
            except (ValidationError, ArgumentTypeError) as exc:
                raise ValidationError(f"chain[{i}].{exc.name}", exc.expected, exc.got) from None
        return cls(tuple(els))

    def get(self, kind):
        for e in self.elements:
            if e.kind == kind:
                return e
        return None

    @property
    def empty(self) -> bool:
        return not self.elements

    @property
    def needs_ticks(self) -> bool:
        """True when an element other than saturation is present (needs sampled control)."""
        return any(e.kind != "saturation" for e in self.elements)

    @property
    def has_sensing(self) -> bool:
        return any(e.kind in ("noise", "quantization") for e in self.elements)

    def consts(self, n: int, period: float) -> ChainConsts:
        g = self.get
        on = np.array([g(k) is not None for k in ELEMENT_NAMES])
        noise, quant, delay, rate, sat, drop = (g(k) for k in ELEMENT_NAMES)
        z = np.zeros(n)
        return ChainConsts(
            on,
            _per_joint("noise.q_std", noise.q_std, n, positive=False) if noise else z,
            _per_joint("noise.dq_std", noise.dq_std, n, positive=False) if noise else z,
            _per_joint("quantization.resolution", quant.resolution, n) if quant else np.ones(n),
            bool(quant and quant.velocity == "difference"),
            int(delay.periods) if delay else 0,
            _per_joint("rate_limit.rate", rate.rate, n) if rate else np.ones(n),
            _per_joint("saturation.limit", sat.limit, n) if sat else np.ones(n),
            float(drop.probability) if drop else 0.0,
            np.ascontiguousarray(np.reshape(drop.bursts, (-1, 2)), dtype=float) if drop and
            drop.bursts else np.zeros((0, 2)),
            int(drop.max_burst) if drop else 0,
            float(period))

    def new_state(self, n: int) -> ChainState:
        noise, drop = self.get("noise"), self.get("packet_drop")
        rng = np.array([_splitmix_seed(noise.seed if noise else 0),
                        _splitmix_seed((drop.seed if drop else 0) + 0x5DEECE66D)], dtype=np.uint64)
        d = self.get("delay")
        counts = np.zeros((6, 3))
        counts[:, 1:] = np.nan
        return ChainState(rng, np.zeros(n), np.zeros(2, dtype=np.int64),
                          np.zeros(((d.periods if d else 0) + 1, n)), np.zeros(n), np.zeros(n),
                          counts, np.zeros(n))


def _splitmix_seed(seed: int) -> int:
    return (int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % 2**64


def counters_dict(counts: np.ndarray, chain: Chain) -> dict:
    """The counters of the elements present, ``{name: {"count", "first_t", "last_t"}}``."""
    out = {}
    for e in chain.elements:
        c = counts[_ORDER[e.kind]]
        out[e.kind] = {"count": int(c[0]),
                       "first_t": None if c[0] == 0 else float(c[1]),
                       "last_t": None if c[0] == 0 else float(c[2])}
    return out


# --- compiled elements ---------------------------------------------------------------------
_GOLD = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@inline_kernel
def uniform(rng, i):
    """A uniform double in [0, 1) from the SplitMix64 stream ``rng[i]`` (advanced)."""
    z = rng[i] + _GOLD
    rng[i] = z
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)


@inline_kernel
def gaussian(rng, i):
    """A standard normal sample (Box-Muller on two uniforms of stream ``rng[i]``)."""
    u1 = 1.0 - uniform(rng, i)  # in (0, 1]
    u2 = uniform(rng, i)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@inline_kernel
def _count(counts, e, t):
    if counts[e, 0] == 0:
        counts[e, 1] = t
    counts[e, 0] += 1
    counts[e, 2] = t


@inline_kernel
def sense(cc, cs, t, q, dq, yq, ydq):
    """The sensing elements at a tick: ``(yq, ydq)`` from the true ``(q, dq)``."""
    n = q.shape[0]
    for i in range(n):
        yq[i] = q[i]
        ydq[i] = dq[i]
    if static(cc.on[NOISE]):
        for i in range(n):
            if cc.q_std[i] > 0:
                yq[i] += cc.q_std[i] * gaussian(cs.rng, 0)
            if cc.dq_std[i] > 0:
                ydq[i] += cc.dq_std[i] * gaussian(cs.rng, 0)
        _count(cs.counts, NOISE, t)
    if static(cc.on[QUANT]):
        changed = False
        for i in range(n):
            v = np.round(yq[i] / cc.q_res[i]) * cc.q_res[i]
            if v != yq[i]:
                changed = True
            yq[i] = v
        if cc.vel_diff:
            if cs.ticks[0] > 0:
                for i in range(n):
                    ydq[i] = (yq[i] - cs.q_prev[i]) / cc.period
                changed = True
            for i in range(n):
                cs.q_prev[i] = yq[i]
        if changed:
            _count(cs.counts, QUANT, t)


@inline_kernel
def actuate(cc, cs, t, tau_cmd, out):
    """The actuation elements at a tick: the applied torque ``out`` from the command.
    Returns the number of consecutive drops when it exceeds ``max_burst`` (the run stops),
    else 0. Advances the tick counter."""
    n = tau_cmd.shape[0]
    u = cs.u
    for i in range(n):
        u[i] = tau_cmd[i]
    tick = cs.ticks[0]
    cs.ticks[0] = tick + 1
    if static(cc.on[DELAY]):
        m = cc.delay + 1
        w = tick % m
        r = (tick - cc.delay) % m
        for i in range(n):
            cs.ring[w, i] = u[i]
        changed = False
        for i in range(n):
            v = cs.ring[r, i] if tick >= cc.delay else 0.0
            if v != u[i]:
                changed = True
            u[i] = v
        if changed:
            _count(cs.counts, DELAY, t)
    if static(cc.on[RATE]):
        changed = False
        for i in range(n):
            step = cc.rate[i] * cc.period
            lo = cs.prev[i] - step
            hi = cs.prev[i] + step
            v = min(max(u[i], lo), hi)
            if v != u[i]:
                changed = True
            u[i] = v
            cs.prev[i] = v
        if changed:
            _count(cs.counts, RATE, t)
    if static(cc.on[SAT]):
        changed = False
        for i in range(n):
            v = min(max(u[i], -cc.limit[i]), cc.limit[i])
            if v != u[i]:
                changed = True
            u[i] = v
        if changed:
            _count(cs.counts, SAT, t)
    if static(cc.on[DROP]):
        dropped = False
        for j in range(cc.bursts.shape[0]):
            if cc.bursts[j, 0] <= t < cc.bursts[j, 1]:
                dropped = True
        if cc.drop_p > 0.0 and uniform(cs.rng, 1) < cc.drop_p:
            dropped = True
        if dropped:
            _count(cs.counts, DROP, t)
            cs.ticks[1] += 1
            for i in range(n):
                out[i] = cs.last[i]
            if cs.ticks[1] > cc.max_burst:
                return cs.ticks[1]
            return 0
        cs.ticks[1] = 0
    for i in range(n):
        out[i] = u[i]
        cs.last[i] = u[i]
    return 0


@inline_kernel
def saturate(cc, cs, t, tau, count):
    """Saturation as a static map (continuous control); counts when ``count``."""
    if not static(cc.on[SAT]):
        return
    changed = False
    for i in range(tau.shape[0]):
        v = min(max(tau[i], -cc.limit[i]), cc.limit[i])
        if v != tau[i]:
            changed = True
        tau[i] = v
    if changed and count:
        _count(cs.counts, SAT, t)
