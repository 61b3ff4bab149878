r"""Closed-loop simulation: plant (1), sensing chain, controller, actuation chain.

.. math::

    M(q)\ddot q + C(q, \dot q)\dot q + N(q) - \tau_e(t) = \tau_a ,

integrated on the exact grid ``t_k = k dt`` by one engine (:mod:`tvic.simulation.engine`):

- ``method="rk4"`` (default): fixed-step RK4. ``control="continuous"`` evaluates the
  controller at every RK4 stage with the true state (the paper's setting; its state,
  rho_hat, is integrated with the plant); ``control="sampled"`` runs it once per control
  period ``T`` (a whole multiple of dt) through the sensing and actuation chain
  (:mod:`tvic.simulation.chain`), holds the torque (zero-order hold) and advances its state
  by forward Euler over ``T``.
- ``method="scipy"``: DOP853 at tight tolerance on the same compiled closed-loop right-hand
  side (continuous control), split at every declared breakpoint, as a cross-check; with a
  budget of right-hand-side evaluations and of wall-clock time.

Every run logs the signals of :mod:`tvic.simulation.layout` at every ``log_every``-th step.
A run stops early with ``status = "diverged"`` at the first non-finite value or the first
value beyond its physical bound (:class:`Bounds`), naming the step, the time, the joint and
the quantity; with ``"failed"`` when a chain element stops it (too many dropped packets);
with ``"interrupted"`` when a KeyboardInterrupt arrives (the engine runs in chunks, so
Python's signal handlers run between them). Whatever was computed is kept.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _static
from .. import _validate as V
from ..controllers import Controller, ImpedanceTask, ReferenceRecord, check_spd_profile
from ..controllers.base import STATUS_MESSAGES
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from ..profiles import Constant, Profile, SignalArrays, as_profile
from . import engine as E
from .chain import Chain, counters_dict
from .effects import PlantEffects
from .layout import FIELDS, LogLayout
from .result import SimulationResult
from .streaming import WindowAccumulator, WinRec

__all__ = ["simulate", "SimulationResult", "Bounds", "Chain", "PlantEffects", "ControlStepper", "CONTROL_MODES",
           "METHODS", "MAX_LOG_BYTES", "WindowAccumulator"]

CONTROL_MODES = ("continuous", "sampled")
METHODS = ("rk4", "scipy")
#: Largest log a run may allocate [bytes] (``log_every`` thins it).
MAX_LOG_BYTES = 4 * 2**30


@dataclass(frozen=True)
class Bounds:
    """Physical bounds beyond which a run counts as diverged (and stops at once).

    Each field is a number, one number per joint (per state entry for ``rho_hat``), or
    None for the default derived from the robot: ``tau``, 10 x the robot's effort limits
    where it has them, else 1e6 Nm; ``dq``, 10 x its velocity limits, else 1e3 rad/s;
    ``q``, 1e3 rad (m for prismatic joints); ``rho_hat``, 1e6 x (1 + max |rho_true|).
    """

    q: object = None
    dq: object = None
    tau: object = None
    rho_hat: object = None

    def resolve(self, plant: ManipulatorModel, n_state: int) -> dict:
        n = plant.n_dof

        def limits(attr):
            f = getattr(plant, attr, None)
            try:
                lim = np.asarray(f() if callable(f) else f, dtype=float) if f is not None else None
            except Exception:  # noqa: BLE001 - a model without the limits
                lim = None
            if lim is None or lim.shape != (n,) or not np.all(np.isfinite(lim) & (lim > 0)):
                return None
            return lim

        def one(name, value, default, size):
            if value is None:
                return np.array(np.broadcast_to(default, (size,)), dtype=float)  # writable
            a = np.atleast_1d(V.array(f"bounds.{name}", value))
            if a.size not in (1, size) or np.any(~(a > 0)):
                raise ValidationError(f"bounds.{name}", f"a number > 0 or {size} numbers > 0", value)
            return np.array(np.broadcast_to(a, (size,)), dtype=float)

        eff, vel = limits("effort_limits"), limits("velocity_limits")
        rmax = float(np.max(np.abs(plant.parameters()), initial=0.0))
        return {
            "q": one("q", self.q, 1e3, n),
            "dq": one("dq", self.dq, 10 * vel if vel is not None else 1e3, n),
            "tau": one("tau", self.tau, 10 * eff if eff is not None else 1e6, n),
            "rho_hat": one("rho_hat", self.rho_hat, 1e6 * (1.0 + rmax), n_state),
        }


# --- records --------------------------------------------------------------------------
class PlantRec(NamedTuple):
    data: object
    work: object
    rho: np.ndarray
    fc: np.ndarray       #: Coulomb friction levels (n,) [Nm]
    fv: np.ndarray       #: viscous friction (n,) [Nm s/rad]
    vc: float            #: Coulomb smoothing velocity [rad/s]
    has_fric: bool       #: any friction (else the friction terms are skipped)
    dist: tuple          #: disturbance signal arrays (tvic.profiles.Signal.arrays)
    has_dist: bool
    dv: np.ndarray       #: (3, n) scratch of the disturbance's evaluation

    #: fields that select code paths (:mod:`tvic._static`)
    STATIC = ("has_fric", "has_dist")


class ModelRec(NamedTuple):
    data: object
    work: object


class CtlRec(NamedTuple):
    consts: object
    work: object
    acc: bool
    tk_step: object = None  #: fixed-shape tokens of the step's arguments (specialised)
    tk_diag: object = None  #: the same for the diagnostics (:mod:`tvic._static`)

    STATIC = ("acc",)


class TaskRec(NamedTuple):
    traj: tuple
    K: tuple
    D: tuple
    has_D: bool
    load: tuple
    sched: tuple
    has_sched: bool

    STATIC = ("has_D", "has_sched")


class Slot(NamedTuple):
    ref: ReferenceRecord
    Kf: np.ndarray
    dKf: np.ndarray
    Df: np.ndarray
    te: np.ndarray
    rho: np.ndarray
    snn: np.ndarray
    sn: np.ndarray
    sp: np.ndarray
    t: np.ndarray


class State(NamedTuple):
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    kq: np.ndarray
    kv: np.ndarray
    kx: np.ndarray
    qs: np.ndarray
    dqs: np.ndarray
    xs: np.ndarray
    tau: np.ndarray
    A: np.ndarray
    A0: np.ndarray
    dx: np.ndarray
    dx2: np.ndarray
    tau_cmd: np.ndarray
    tau_app: np.ndarray
    tau_hold: np.ndarray
    ddq_meas: np.ndarray
    x_log: np.ndarray
    yq: np.ndarray
    ydq: np.ndarray
    Mp: np.ndarray
    h: np.ndarray
    rhs: np.ndarray
    Ma: np.ndarray
    sw: np.ndarray
    diag: np.ndarray
    info: np.ndarray
    val: np.ndarray
    n_rows: np.ndarray


class LogRec(NamedTuple):
    rows: np.ndarray   #: the log, (n_rows, width); (1, width) for a ring log
    off: np.ndarray    #: offsets of the fields in a row (FIELDS[1:] order)
    every: int         #: log every k-th step
    sched: bool        #: the plant's parameters follow a schedule
    ring: bool         #: every row goes to rows[0] (only the latest row is kept)
    fold: bool         #: each row is folded into the window metrics ``W`` as it is logged
    W: WinRec          #: the window metrics' sums (:mod:`tvic.simulation.streaming`)

    STATIC = ("sched", "ring", "fold")


class Opts(NamedTuple):
    dt: float
    n_steps: int
    sampled: bool
    hold: int
    diag_step: bool
    bq: np.ndarray
    bdq: np.ndarray
    bx: np.ndarray
    btau: np.ndarray

    STATIC = ("sampled", "diag_step")


def _slot(task_n: int, p_plant: int, rho: np.ndarray) -> Slot:
    ref = ReferenceRecord.empty(task_n)
    n = task_n
    return Slot(ref, ref.K.reshape(-1), ref.dK.reshape(-1), ref.D.reshape(-1), np.zeros(n),
                rho.copy(), np.zeros(n * n), np.zeros(n), np.zeros(p_plant), np.array([np.nan]))


def _state(n: int, p: int, q0, dq0, x0) -> State:
    z = np.zeros
    return State(q0.copy(), dq0.copy(), x0.copy(), z((4, n)), z((4, n)), z((4, p)), z(n), z(n),
                 z(p), z(n), z((n, n)), z((n, n)), z(p), z(p), z(n), z(n), z(n), z(n), x0.copy(),
                 z(n), z(n), z((n, n)), z(n), z(n), z((n, n)), z((n, n + 1)), z(n + 2 + n * n),
                 z(4, dtype=np.int64), z(2), z(1, dtype=np.int64))


def _writable(rec):
    """``rec`` (a record: nested named tuples of arrays and numbers) with every read-only
    array replaced by a writable copy. A read-only array is another numba type, for which
    the whole loop would be compiled again (a minute on 2 cores): a user's array or a
    broadcast view must not decide that."""
    if type(rec) is np.ndarray:
        return rec if rec.flags.writeable else rec.copy()
    if isinstance(rec, tuple):
        vals = None
        for i, v in enumerate(rec):
            w = _writable(v) if isinstance(v, (np.ndarray, tuple)) else v
            if w is not v:
                if vals is None:
                    vals = list(rec)
                vals[i] = w
        if vals is None:
            return rec
        return type(rec)(*vals) if hasattr(rec, "_fields") else tuple(vals)
    if isinstance(rec, np.ndarray):  # a subclass
        return rec if rec.flags.writeable else rec.copy()
    return rec


#: Signal arrays of the constant profiles a run uses when the task has no damping or the
#: plant no parameter schedule, by value (read-only constants of the loop, so shared).
_CONSTANT_ARRAYS: dict = {}


def _constant_arrays(value: np.ndarray) -> SignalArrays:
    """``Constant(value).signal.arrays()``, memoised on ``value`` (about 20 us each)."""
    key = (value.shape, value.tobytes())
    a = _CONSTANT_ARRAYS.get(key)
    if a is None:
        if len(_CONSTANT_ARRAYS) > 64:
            _CONSTANT_ARRAYS.clear()
        a = _CONSTANT_ARRAYS[key] = Constant(value.copy()).signal.arrays()
    return a


#: The plant record's effect fields of a plant without friction or disturbance, per joint
#: count (:meth:`PlantEffects.arrays`, about 40 us to build).
_NO_EFFECTS: dict = {}


class ClosedLoop:
    """The constant parts of one closed loop (plant, controller, task, load, chain), built
    once; :meth:`workspace` makes the mutable records of one run (one per thread)."""

    def __init__(self, plant, controller, task, load, chain, plant_params, period, effects=None):
        n, p_plant = plant.n_dof, plant.n_params
        if effects is None:  # constants the engine only reads: shared by such runs
            fx = _NO_EFFECTS.get(n)
            if fx is None:
                fx = _NO_EFFECTS[n] = PlantEffects().arrays(n)
            self.effects = fx
        else:
            self.effects = effects.arrays(n)
        self.plant, self.controller, self.task, self.load, self.chain = (plant, controller, task,
                                                                          load, chain)
        self.n, self.p_plant, self.p = n, p_plant, controller.n_state
        pc = plant.compiled()
        if pc is None:
            raise ValidationError("plant", "a model with compiled dynamics "
                                  "(ManipulatorModel.compiled())", plant)
        self._pc = pc
        self._cc = controller.engine_parts()
        self._cm = controller.model.compiled()
        self.rho_p = np.array(plant.parameters(), dtype=float)
        D = task.damping.signal.arrays() if task.damping is not None else \
            _constant_arrays(np.zeros((n, n)))
        sched = plant_params.signal.arrays() if plant_params is not None else \
            _constant_arrays(self.rho_p)
        self.T = _writable(TaskRec(task.trajectory.signal.arrays(),
                                   task.stiffness.signal.arrays(), D,
                                   task.damping is not None, load.signal.arrays(),
                                   sched, plant_params is not None))
        self.period = period
        self.chain_consts = _writable(chain.consts(n, period))

    def workspace(self, q0, dq0, x0):
        """``(P, Cm, ctl, ga, gb, S, cs)``: the mutable records of a run."""
        pc, cm, cc = self._pc, self._cm, self._cc
        P = _writable(PlantRec(pc.data, pc.make_work(), self.rho_p, *self.effects,
                               np.zeros((3, self.n))))
        # one model scratch when plant and controller share the compiled model (its caches,
        # such as the 2R's trigonometry at the current q, then serve both)
        Cm = _writable(ModelRec(cm.data, P.work if cm is pc else cm.make_work()))
        consts, make_work, acc = cc
        ctl = _writable(CtlRec(consts, make_work(), acc))
        ga, gb = _slot(self.n, self.p_plant, self.rho_p), _slot(self.n, self.p_plant, self.rho_p)
        S = _state(self.n, self.p, q0, dq0, x0)
        return P, Cm, ctl, ga, gb, S, self.chain.new_state(self.n)


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValidationError(name, f"one of {list(allowed)}", value)
    return value


def simulate(plant: ManipulatorModel, controller: Controller, task: ImpedanceTask,
             load: Profile | None = None, *, horizon: float, dt: float = 1e-3, q0=None, dq0=None,
             rho0=None, control: str = "continuous", control_period: float | None = None,
             chain: Chain | None = None, method: str = "rk4", rtol: float = 1e-10,
             atol: float = 1e-12, plant_params: Profile | None = None, log_every: int = 1,
             bounds: Bounds | None = None, max_evaluations: int = 20_000_000,
             max_seconds: float | None = None, progress=None,
             backend: str | None = None, effects: PlantEffects | None = None,
             windows=None, keep_signals: bool = True,
             specialize: bool = False) -> SimulationResult:
    """Simulate the closed loop.

    Parameters
    ----------
    plant : ManipulatorModel
        The true plant (compiled dynamics); its own ``parameters()`` are the true rho.
    controller : Controller
        The control law (:class:`~tvic.controllers.MRAC`, :class:`~tvic.controllers.ModelBased`,
        :class:`~tvic.controllers.Comparison` or any registered type).
    task : ImpedanceTask
        Desired trajectory q_d(t), stiffness K(t) and optional damping D(t).
    load : Profile, shape (n,), optional
        External torque tau_e(t) [Nm]; zero if omitted.
    horizon : float
        Final time [s], a whole number of steps, >= dt.
    dt : float
        Integration step [s], > 0.
    q0, dq0 : array, shape (n,), optional
        Initial state; default ``q0 = q_d(0)``, ``dq0 = 0`` (SPEC section 4).
    rho0 : array, shape (n_state,), optional
        Initial controller state (MRAC: rho_hat(0)); default zeros.
    control : {"continuous", "sampled"}
        Controller at every RK4 stage, or once per ``control_period`` through the chain.
    control_period : float, optional
        Sampling period [s], a whole multiple of ``dt`` and no longer than the horizon;
        default ``dt``.
    chain : Chain, optional
        Sensing and actuation elements (:mod:`tvic.simulation.chain`); all but saturation
        need sampled control.
    method : {"rk4", "scipy"}
        Fixed-step RK4, or DOP853 at ``rtol``/``atol`` (> 0) on the same right-hand side.
    plant_params : Profile, shape (n_params,), optional
        The plant's true parameters over time (a payload picked up mid-run); default the
        plant's own constant ``parameters()``. The logged V uses the current ones.
    log_every : int
        Log every k-th step (default every step); the log may use at most
        :data:`MAX_LOG_BYTES`.
    bounds : Bounds, optional
        Physical bounds that stop a diverging run (defaults derived from the robot).
    max_evaluations, max_seconds : optional
        Budget of the scipy method (right-hand-side evaluations, wall-clock seconds).
    progress : callable, optional
        ``progress(k, n_steps)``, called between chunks of the run (a UI's progress bar).
    backend : None or "compiled"
        Accepted for compatibility; there is one engine.
    effects : PlantEffects, optional
        Joint friction and an unmeasured disturbance torque of the true plant
        (:mod:`tvic.simulation.effects`); default none.
    windows : sequence of (name, t0, t1), optional
        Closed time windows [s] (``t1`` may be ``inf``) whose metrics
        (:mod:`tvic.simulation.streaming`: RMSE and peak of e, RMSE, mean and peak of
        tau_a, the smallest eigenvalue of sym(K_D), the largest rise of V) are accumulated
        as the run proceeds, into ``result.meta["window_metrics"]`` (``{name: metrics}``).
    keep_signals : bool
        Keep every logged sample (default). False: the log is one row, overwritten at
        each logged sample (memory independent of the horizon), and ``signals`` holds the
        last logged sample only (``meta["signals_kept"] == "last"``). Either way the engine
        folds each row into the ``windows``' sums as it writes it.
    specialize : bool
        Compile the fixed-step loop for this configuration (:mod:`tvic._static`): its sizes
        and the options it uses become compile-time constants and its scratch lives on the
        stack. The same loop body and the same laws run, and the numbers are the same to the
        last bit in the tests; the loop is about twice as fast (the paper run:
        ``benchmarks/bench_paper2r.py``), at the price of one compilation per configuration
        (about a minute here, cached on disk) instead of one per (controller type, model
        family). A configuration is the sizes, the options in use (control mode, chain
        elements, controller options, task damping, parameter schedule, plant effects), the
        types, the structure of the task's signals of at most :data:`MAX_FIXED_SEGMENTS`
        segments (segments, polynomial degree, sinusoids) and the number of ``windows``
        and breakpoints; the values (gains, the profiles' numbers, horizon, seeds) are
        free. Worth it for many runs of one configuration (sweeps, Monte Carlo, a
        benchmark); ignored by ``method="scipy"``.

    Returns
    -------
    SimulationResult
        Status "ok", "diverged", "failed" or "interrupted", with every signal computed.
    """
    if not isinstance(plant, ManipulatorModel):
        raise ValidationError("plant", "a ManipulatorModel", plant)
    if not isinstance(controller, Controller):
        raise ValidationError("controller", "a tvic controller (tvic.controllers.Controller)",
                              controller)
    if not isinstance(task, ImpedanceTask):
        raise ValidationError("task", "an ImpedanceTask", task)
    if backend not in (None, "auto", "compiled"):
        raise ValidationError("backend", "None or 'compiled' (there is one engine)", backend)
    n = plant.n_dof
    if task.n_dof != n:
        raise ValidationError("task", f"{n} joints (the plant's)", task.n_dof)
    if controller.model.n_dof != n or controller.model.n_params != plant.n_params:
        raise ValidationError(
            "controller.model", f"the plant's parameterisation ({n} joints, {plant.n_params} "
            "parameters; V of Theorem 1 compares rho_hat with the plant's rho)",
            f"{controller.model.n_dof} joints, {controller.model.n_params} parameters")
    if getattr(controller, "needs_task_damping", False) and task.damping is None:
        raise ValidationError("task.damping", "a damping profile D(t) for the model-based law "
                              "(or the controller's damping_gamma)", None)
    dt = V.scalar("dt", dt, positive=True)
    horizon = V.scalar("horizon", horizon, positive=True)
    if dt > horizon:
        raise ValidationError("dt", f"a step no longer than the horizon ({horizon} s)", dt)
    n_steps = V.whole_steps(horizon, dt)
    _choice("control", control, CONTROL_MODES)
    _choice("method", method, METHODS)
    log_every = V.positive_int("log_every", log_every)
    rtol = V.scalar("rtol", rtol, positive=True)
    atol = V.scalar("atol", atol, positive=True)
    hold = 1
    if control_period is not None:
        cp = V.scalar("control_period", control_period, positive=True)
        if cp > n_steps * dt * (1 + 1e-12):
            raise ValidationError("control_period", f"a period no longer than the horizon "
                                  f"({n_steps * dt} s)", cp)
        hold = round(cp / dt)
        if hold < 1 or abs(hold * dt - cp) > 1e-9 * cp:
            raise ValidationError("control_period", f"a whole multiple of dt={dt} s", cp)
    if control == "continuous" and hold != 1:
        raise ValidationError("control_period", "None with continuous control (use "
                              "control='sampled')", control_period)
    chain = Chain() if chain is None else chain
    if not isinstance(chain, Chain):
        raise ValidationError("chain", "a tvic.simulation.Chain", chain)
    if chain.needs_ticks and control != "sampled":
        raise ValidationError("control", "'sampled' with chain elements other than saturation "
                              f"({[e.kind for e in chain.elements]})", control)
    if control == "continuous" and chain.get("saturation") and controller.acc_feedback:
        raise ValidationError("chain", "no saturation with an acceleration-feedback law under "
                              "continuous control (the algebraic loop would be clipped)",
                              "saturation")
    if method == "scipy" and control != "continuous":
        raise ValidationError("control", "'continuous' with method='scipy'", control)
    bounds = Bounds() if bounds is None else bounds
    if not isinstance(bounds, Bounds):
        raise ValidationError("bounds", "a tvic.simulation.Bounds", bounds)
    b = bounds.resolve(plant, controller.n_state)
    layout = LogLayout(n, controller.n_state)
    n_rows = n_steps // log_every + 1
    if keep_signals and n_rows * layout.width * 8 > MAX_LOG_BYTES:
        raise ValidationError("horizon", f"a log of at most {MAX_LOG_BYTES / 2**30:.0f} GiB "
                              f"(use log_every; this run would log {n_rows} rows of "
                              f"{layout.width} numbers)", horizon)
    load = Constant(np.zeros(n)) if load is None else as_profile("load", load, (n,))
    check_spd_profile("task.stiffness", task.stiffness, t_end=n_steps * dt)
    if task.damping is not None:
        check_spd_profile("task.damping", task.damping, t_end=n_steps * dt)
    ref0 = task.reference(0.0)
    q0 = ref0.qd.copy() if q0 is None else V.array("q0", q0, (n,))
    dq0 = np.zeros(n) if dq0 is None else V.array("dq0", dq0, (n,))
    x0 = controller.initial_state(rho0)
    if plant_params is not None:
        plant_params = as_profile("plant_params", plant_params, (plant.n_params,))
    max_evaluations = V.positive_int("max_evaluations", max_evaluations)
    if max_seconds is not None:
        max_seconds = V.scalar("max_seconds", max_seconds, positive=True)

    if not isinstance(keep_signals, (bool, np.bool_)):
        raise ValidationError("keep_signals", "True or False", keep_signals)
    if not isinstance(specialize, (bool, np.bool_)):
        raise ValidationError("specialize", "True or False", specialize)
    windows = None if windows is None else _windows("windows", windows)
    if effects is not None and not isinstance(effects, PlantEffects):
        raise ValidationError("effects", "a tvic.simulation.PlantEffects", effects)
    cl = ClosedLoop(plant, controller, task, load, chain, plant_params, hold * dt, effects)
    meta = {
        "plant": plant.name, "controller": controller.name, "n_dof": n, "dt": dt,
        "horizon": n_steps * dt, "n_steps": n_steps, "control": control,
        "control_period": hold * dt, "method": method, "backend": "compiled",
        "log_every": log_every,
        "breakpoints": np.unique(np.concatenate([task.breakpoints, load.breakpoints] + (
            [plant_params.breakpoints] if plant_params is not None else []) + (
            [effects.breakpoints] if effects is not None else []))).tolist(),
        "rho_true": plant.parameters().tolist(),
        "parameter_names": plant.parameter_names,
        "joint_names": plant.joint_names,
        "gamma": getattr(controller, "gamma", None) or getattr(controller, "damping_gamma", None),
        "chain": [{"type": e.kind, **{k: _plain(v) for k, v in vars(e).items()}}
                  for e in chain.elements],
        "bounds": {k: v.tolist() for k, v in b.items()},
        "effects": effects.describe() if effects is not None else None,
        "specialized": bool(specialize) and method == "rk4",
    }
    opts = Opts(dt, n_steps, control == "sampled", hold,
                bool(chain.has_sensing), b["q"], b["dq"], b["rho_hat"], b["tau"])
    acc = None if windows is None else WindowAccumulator(
        windows, n, dt, log_every, meta["breakpoints"], layout)
    if method == "scipy":
        meta.update(rtol=rtol, atol=atol)
        res = _run_scipy(cl, q0, dq0, x0, opts, layout, log_every, meta, rtol, atol,
                         max_evaluations, max_seconds)
        if acc is not None:
            acc.update(res.signals)
            res.meta["window_metrics"] = acc.result()
        if not keep_signals:
            res.signals = {k: v[-1:].copy() for k, v in res.signals.items()}
            res.meta["signals_kept"] = "last"
        return res
    return _run_rk4(cl, q0, dq0, x0, opts, layout, log_every, meta, progress, acc,
                    keep_signals, bool(specialize))


def _is_inf(v) -> bool:
    return isinstance(v, (float, np.floating)) and v == math.inf


def _windows(name, windows) -> list:
    """``[(name, t0, t1), ...]`` checked: names unique strings, ``0 <= t0 <= t1`` [s]."""
    if isinstance(windows, (str, bytes)) or not hasattr(windows, "__iter__"):
        raise ValidationError(name, "a sequence of (name, t0, t1)", windows)
    out = []
    for i, w in enumerate(windows):
        if not isinstance(w, (tuple, list)) or len(w) != 3 or not isinstance(w[0], str):
            raise ValidationError(f"{name}[{i}]", "(name, t0, t1) with a string name", w)
        t0 = V.scalar(f"{name}[{i}].t0", w[1], nonneg=True)
        t1 = math.inf if _is_inf(w[2]) else V.scalar(f"{name}[{i}].t1", w[2])
        if t1 < t0:
            raise ValidationError(f"{name}[{i}]", "0 <= t0 <= t1 [s]", w)
        out.append((w[0], t0, t1))
    names = [w[0] for w in out]
    if len(set(names)) != len(names):
        raise ValidationError(name, "unique window names", names)
    return out


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _new_log(layout, n_rows, sched, log_every, acc=None, ring=False):
    """The log record: ``n_rows`` rows (one for a ``ring`` log), folded into ``acc`` (a
    :class:`WindowAccumulator`) as they are written when one is given."""
    off = np.array([layout.offset(f.name) for f in FIELDS[1:]], dtype=np.int64)
    fold = acc is not None
    if acc is None:
        acc = WindowAccumulator((), layout.n, 1.0, 1, (), layout)
    rows = np.empty((1, layout.width)) if ring else _log_rows(n_rows, layout.width)
    return LogRec(rows, off, log_every, sched, bool(ring), fold, acc.record)


#: Log buffers of finished runs that no result references any more are reused by the next
#: run of the same size (at most this many kept, each at most :data:`POOL_MAX_BYTES`).
POOL_SIZE = 2
POOL_MAX_BYTES = 64 << 20
_POOL: list = []
_POOL_LOCK = threading.Lock()


def _log_rows(n_rows: int, width: int) -> np.ndarray:
    """An uninitialised ``(n_rows, width)`` log buffer. A fresh one of 5 MB (the paper run)
    costs about 1 ms of page faults as the loop first writes it; one that a previous run
    used and nothing references any more (no result, no view of its signals: its only
    reference is the pool's) is written warm. The engine writes every row a result shows."""
    nbytes = 8 * n_rows * width
    if nbytes > POOL_MAX_BYTES:
        return np.empty((n_rows, width))
    with _POOL_LOCK:
        for i in range(len(_POOL)):
            a = _POOL[i]
            # references: the pool's list, ``a``, getrefcount's argument (a result's
            # signals are views, which reference their base)
            if a.shape == (n_rows, width) and sys.getrefcount(a) <= 3:
                del _POOL[i]
                _POOL.append(a)  # most recently used last
                return a
        a = np.empty((n_rows, width))
        _POOL.append(a)
        if len(_POOL) > POOL_SIZE:
            _POOL.pop(0)
        return a


#: First chunk [steps] of a run of a configuration whose speed is not known yet.
FIRST_CHUNK = 2048
#: The driver's chunks last about this long [s], so that signal handlers, progress bars
#: and a sweep's stop request are served between them.
CHUNK_SECONDS = 0.1
#: The speed [steps/s] measured on the last chunk of the last run of each configuration
#: (:func:`_rate_key`): the next run's first chunk is :data:`CHUNK_SECONDS` of it, so that a
#: short run (a sweep's) is one compiled call and a long one is still cut every 0.1 s.
_RATES: dict = {}


def _rate_key(cl, O, specialize, keep_signals, log_every):
    """What a run's speed mostly depends on: the plant's and the controller's types, the
    sizes, the control mode, the chain's elements, the loop and the log."""
    return (type(cl.plant), cl.n, type(cl.controller), cl.p, bool(O.sampled),
            tuple(e.kind for e in cl.chain.elements), bool(specialize), bool(keep_signals),
            log_every == 1)


def _clamp_chunk(steps: float) -> int:
    return int(min(max(steps, 256), 1 << 22))


_TOKENS: dict = {}


#: Signals of at most this many segments get fixed-shape views in a specialised loop (their
#: loops over segments, channels and sinusoids then unroll); longer ones (a CSV profile)
#: stay of run-time shape, so that their length does not make a configuration of its own.
MAX_FIXED_SEGMENTS = 16


def _task_token(T):
    """The :class:`View` token of the task's signals (:class:`TaskRec`): a fixed shape for
    each signal of at most :data:`MAX_FIXED_SEGMENTS` segments."""
    toks = tuple(_static.view_any(v) if isinstance(v, SignalArrays)
                 and v.origins.shape[0] <= MAX_FIXED_SEGMENTS else None for v in T)
    return toks if any(t is not None for t in toks) else None


def _log_token(L):
    """The :class:`View` token of the log record: fixed shapes for the row offsets, the
    window sums (their number of windows, and of breakpoints up to
    :data:`MAX_FIXED_SEGMENTS`) and, for a ring log, its one row; a full log's rows stay of
    run-time shape (the horizon is not part of a configuration)."""
    W = L.W
    tW = _static.view_any(W._replace(bps=W.bps if W.bps.size <= MAX_FIXED_SEGMENTS
                                     else None))
    return tuple(L._replace(rows=_static.view_any(L.rows) if L.ring else None,
                            off=_static.view_any(L.off), every=None, sched=None, ring=None,
                            fold=None, W=tW))


def _tokens(P, Cm, ctl, ga, S, O, share, T, L):
    """The tokens of :func:`_specialised`. They depend on the shapes only, which the
    compiled model, controller, sizes and the task's signals' structure (segments,
    polynomial degree, sinusoids) fix: memoised on those (a run's own arrays are new,
    their shapes are not)."""
    key = (type(P.data), type(ctl.consts), S.q.shape[0], S.x.shape[0], P.rho.shape[0],
           share, _shapes(P), _shapes(Cm), _shapes(ctl), _shapes(T), _shapes(L.off),
           _shapes(L.W), L.rows.shape[1] if L.ring else None)
    tok = _TOKENS.get(key)
    if tok is not None:
        return tok
    view = _static.view_any
    head = (view(ctl.work), view(Cm.data), view(Cm.work), view(S.q), view(ga.ref), view(S.x))
    tok = ((_static.token(P, stack=("work", "dv"), skip=("dist",)),
            _static.token(Cm, skip=("work",) if share else (), stack=("work",)),
            _static.token(ctl, stack=("work",), skip=("tk_step", "tk_diag")),
            _static.token(ga),
            _static.token(S, stack=S._fields),
            _static.token(O),
            _task_token(T),
            _log_token(L)),
           head + (view(S.A),),
           head + (view(S.Mp), view(P.rho), view(S.diag)))
    if len(_TOKENS) > 256:
        _TOKENS.clear()
    _TOKENS[key] = tok
    return tok


def _shapes(rec):
    """The shapes (and dtypes) of the arrays of a record, nested like it."""
    if isinstance(rec, np.ndarray):
        return rec.shape, rec.dtype.char, rec.flags.c_contiguous
    if isinstance(rec, tuple):
        return tuple([_shapes(v) if isinstance(v, (np.ndarray, tuple)) else None
                      for v in rec])
    return None


def _specialised(P, Cm, ctl, T, ga, S, cc, L, O):
    """The records of :func:`engine.run_static`: the same arrays, the static fields
    encoded as types (:func:`tvic._static.specialise_static`), and the tokens ``(tP, tCm,
    tctl, tg, tS, tO)`` that put the scratch on the stack and give the constants fixed
    shapes. Returns ``(P, Cm, ctl, T, cc, L, O, tok, share)``."""
    sp = _static.specialise_static
    share = Cm.work is P.work
    tok, tk_step, tk_diag = _tokens(P, Cm, ctl, ga, S, O, share, T, L)
    # the controller's step and diagnostics see their arguments' shapes as constants
    ctl = ctl._replace(tk_step=tk_step, tk_diag=tk_diag)
    return (sp(P), sp(Cm), sp(ctl), sp(T), sp(cc), sp(L), sp(O), tok,
            _static.specialise_static_value(share))


def _run_rk4(cl: ClosedLoop, q0, dq0, x0, O, layout, log_every, meta, progress, acc=None,
             keep_signals=True, specialize=False):
    P, Cm, ctl, ga, gb, S, cs = cl.workspace(q0, dq0, x0)
    n_total_rows = O.n_steps // log_every + 1
    # a run that keeps only its window metrics logs into one row (the latest): the engine
    # folds each row into the metrics as it writes it, so memory does not grow with the
    # horizon and nothing is folded afterwards
    ring = not keep_signals
    L = _new_log(layout, n_total_rows, cl.T.has_sched, log_every, acc, ring)
    total = O.n_steps + 1
    if specialize:
        Ps, Cms, ctls, Ts, ccs, Ls, Os, tok, share = _specialised(
            P, Cm, ctl, cl.T, ga, S, cl.chain_consts, L, O)

        def step(k, k1):
            return E.run_static(Ps, Cms, ctls, Ts, ga, gb, S, ccs, cs, Ls, Os, k, k1, tok,
                                share)
    else:
        def step(k, k1):
            return E.run(P, Cm, ctl, cl.T, ga, gb, S, cl.chain_consts, cs, L, O, k, k1)
    rkey = _rate_key(cl, O, specialize, keep_signals, log_every)
    rate = _RATES.get(rkey)
    k, chunk = 0, FIRST_CHUNK if rate is None else _clamp_chunk(rate * CHUNK_SECONDS)
    status = E.OK
    interrupted = False
    if progress is not None:
        progress(0, O.n_steps)
    try:
        while k < total:
            k1 = min(total, k + chunk)
            t0 = time.perf_counter()
            status = step(k, k1)
            el = time.perf_counter() - t0
            if status != E.OK:
                break
            if k1 - k >= 256 and el > 0.0:
                _RATES[rkey] = (k1 - k) / el
            k = k1
            if progress is not None:
                progress(min(k, O.n_steps), O.n_steps)
            # chunks of about CHUNK_SECONDS, so that signals and progress bars are served
            chunk = _clamp_chunk(chunk * CHUNK_SECONDS / max(el, 1e-6))
    except KeyboardInterrupt:
        interrupted = True
    n_kept = int(S.n_rows[0])
    if acc is not None:
        acc.next_row = n_kept  # every row written was folded
    if ring:
        sig = layout.views(L.rows[:min(n_kept, 1)].copy(), O.dt * log_every)
        sig["t"] = (max(n_kept - 1, 0) + np.arange(min(n_kept, 1))) * (O.dt * log_every)
        meta["signals_kept"] = "last"
    else:
        sig = layout.views(L.rows[:n_kept], O.dt * log_every)
    res = SimulationResult(sig, meta=meta)
    res.meta["chain_counters"] = counters_dict(cs.counts, cl.chain)
    if acc is not None:
        res.meta["window_metrics"] = acc.result()
    if interrupted:
        res.status = "interrupted"
        t = (n_kept - 1) * log_every * O.dt if n_kept else 0.0
        res.message = (f"interrupted after {n_kept} logged samples (t = {t:.6g} s); "
                       "the computed part is kept")
    elif status != E.OK:
        res.status = "failed" if status == E.DROP_BURST else "diverged"
        res.message = failure_message(S, O.dt, cl.plant, cl.controller)
    return res


def failure_message(S, dt, plant, controller) -> str:
    """The account of a stopped run, naming the step, the time and the cause."""
    status, step, what, j = (int(v) for v in S.info)
    t = step * dt
    head = f"step {step} (t = {t:.6g} s)"
    if status == E.CONTROLLER:
        return f"diverged at {head}: the controller stopped: {STATUS_MESSAGES.get(what, what)}"
    if status == E.SINGULAR_PLANT:
        return f"diverged at {head}: the plant's inertia matrix is singular or not finite"
    if status == E.DROP_BURST:
        return (f"failed at {head}: {what} consecutive control packets dropped, more than the "
                "chain's max_burst")
    qname = E.QUANTITIES[what]
    names = (plant.parameter_names if controller.n_state == plant.n_params else
             [f"x{i + 1}" for i in range(controller.n_state)]) if qname == "rho_hat" \
        else plant.joint_names
    which = names[j] if j < len(names) else str(j)
    val, bound = float(S.val[0]), float(S.val[1])
    if status == E.NONFINITE:
        return f"diverged at {head}: {qname} of {which} (index {j}) is not finite ({val})"
    unit = {"q": "rad", "dq": "rad/s", "tau_a": "Nm", "rho_hat": ""}[qname]
    key = {"q": "q", "dq": "dq", "tau_a": "tau", "rho_hat": "rho_hat"}[qname]
    return (f"diverged at {head}: {qname} of {which} (index {j}) = {val:.6g} {unit} is beyond "
            f"its bound {bound:.6g} {unit} (Bounds.{key}; pass bounds= to change it)")


def _run_scipy(cl, q0, dq0, x0, O, layout, log_every, meta, rtol, atol, max_evals, max_seconds):
    """DOP853 between consecutive breakpoints; a piecewise definition is evaluated on the
    open-left interval it holds on (t just after a breakpoint uses the right piece)."""
    from scipy.integrate import solve_ivp

    P, Cm, ctl, ga, gb, S, cs = cl.workspace(q0, dq0, x0)
    n, p = cl.n, cl.p
    T = O.n_steps * O.dt
    grid = np.arange(O.n_steps + 1) * O.dt
    keep = np.arange(0, O.n_steps + 1, log_every)
    bps = [b for b in meta["breakpoints"] if 0.0 < b < T]
    edges = [0.0] + bps + [T]
    X = np.full((O.n_steps + 1, 2 * n + p), np.nan)
    x = np.concatenate([q0, dq0, x0])
    X[0] = x
    ydot = np.zeros(2 * n + p)
    count = [0]
    t_start = time.perf_counter()

    class _Stop(Exception):
        pass

    done, status, message = 1, "ok", ""
    try:
        for a, bnd in zip(edges[:-1], edges[1:]):
            t_left = np.nextafter(a, np.inf)

            def f(t, y):
                count[0] += 1
                if count[0] > max_evals or (max_seconds is not None and count[0] % 256 == 0
                                            and time.perf_counter() - t_start > max_seconds):
                    raise _Stop()
                st = E.rhs(P, Cm, ctl, cl.T, ga, S, cl.chain_consts, cs,
                           t_left if t <= a else t, np.ascontiguousarray(y), ydot)
                if st != E.OK:
                    ydot[:] = np.nan
                return ydot.copy()

            idx = np.flatnonzero((grid > a) & (grid <= bnd + 1e-12))
            sol = solve_ivp(f, (a, bnd), x, method="DOP853", rtol=rtol, atol=atol,
                            t_eval=grid[idx])
            m = sol.y.shape[1]
            if m:
                X[idx[:m]] = sol.y.T
            ok_rows = np.all(np.isfinite(X[idx[:m]]), axis=1) if m else np.zeros(0, bool)
            good = int(np.argmin(ok_rows)) if m and not ok_rows.all() else m
            done = int(idx[0]) + good if idx.size else done
            if sol.status != 0 or good < idx.size:
                status, message = "diverged", (f"the scipy solver stopped on ({a}, {bnd}] s at "
                                               f"t = {grid[done - 1]:.6g} s: {sol.message}")
                break
            x = sol.y[:, -1]
    except _Stop:
        status = "failed"
        why = (f"more than {max_evals} right-hand-side evaluations" if count[0] > max_evals
               else f"more than {max_seconds} s of wall-clock time")
        done = int(np.flatnonzero(np.all(np.isfinite(X), axis=1))[-1]) + 1
        message = f"the scipy solver used its budget ({why}) by t = {grid[done - 1]:.6g} s"
    except KeyboardInterrupt:
        status = "interrupted"
        done = int(np.flatnonzero(np.all(np.isfinite(X), axis=1))[-1]) + 1
        message = f"interrupted at t = {grid[done - 1]:.6g} s; the computed part is kept"
    rows = keep[keep < done]
    L = _new_log(layout, len(rows), cl.T.has_sched, log_every)
    Y = np.ascontiguousarray(X[rows])
    kept = E.log_states(P, Cm, ctl, cl.T, ga, S, cl.chain_consts, cs, L, O, Y, grid[rows],
                        len(rows))
    res = SimulationResult(layout.views(L.rows[:kept], O.dt * log_every), status, message, meta)
    res.meta["rhs_evaluations"] = count[0]
    return res


class ControlStepper:
    """The compiled controller and chain for a plant stepped by an outside engine (MuJoCo):
    :meth:`tick` runs one control period (sense, control, actuate) through the same
    compiled function as the engine's sampled control, and returns the torque to hold.

    Parameters
    ----------
    controller : Controller
    task : ImpedanceTask
    control_period : float
        T [s] (the controller state advances by forward Euler over T at each tick).
    chain : Chain, optional
    load : Profile, optional
        The external torque the controller measures (law (36)); zero if omitted.
    rho0 : array, optional
        Initial controller state.
    """

    def __init__(self, controller: Controller, task: ImpedanceTask, control_period: float, *,
                 chain: Chain | None = None, load: Profile | None = None, rho0=None):
        n = controller.model.n_dof
        self.period = V.scalar("control_period", control_period, positive=True)
        load = Constant(np.zeros(n)) if load is None else as_profile("load", load, (n,))
        self.cl = ClosedLoop(controller.model, controller, task, load,
                             Chain() if chain is None else chain, None, self.period)
        x0 = controller.initial_state(rho0)
        z = np.zeros(n)
        self._P, self._Cm, self._ctl, self._g, _, self._S, self._cs = self.cl.workspace(z, z, x0)
        # the measured state, copied into fixed float64 buffers (so that the compiled entry
        # points below always see the types they were compiled for)
        self._q, self._dq, self._a = np.zeros(n), np.zeros(n), np.zeros(n)
        self._zero = np.zeros(n)  # the acceleration passed without one (read only)
        self._entry = None

    def _resolve_entry_points(self):
        """The compiled entry points of ``eval_slot`` and ``tick`` for this stepper's record
        types (numba's per-call type resolution of the records costs about ten times the
        control step itself); None when they cannot be resolved (the dispatchers are then
        used, with the same result)."""
        import numba

        def entry(f, args):
            try:
                return f.overloads[tuple(numba.typeof(a) for a in args)].entry_point
            except (KeyError, AttributeError, ValueError, TypeError):
                return None

        ev = entry(E.eval_slot, (self.cl.T, self._g, 0.0))
        tk = entry(E.tick, (self._Cm, self._ctl, self._g, self._S, self.cl.chain_consts,
                            self._cs, 0.0, self._q, self._dq, self._S.x, self._a, self.period))
        return (ev, tk) if ev is not None and tk is not None else None

    def compiled_records(self) -> tuple:
        """``(T, g, Cm, ctl, S, cc, cs)``: the records :func:`tvic.simulation.engine.tick`
        takes (task signals, reference slot, controller model, controller, engine state,
        chain constants and state), for a compiled loop around an outside plant
        (:mod:`tvic.mujoco`) that calls ``eval_slot(T, g, t)`` and ``tick`` itself. They are
        this stepper's own: :meth:`tick`, :attr:`state` and :attr:`counters` see every
        update made through them."""
        return (self.cl.T, self._g, self._Cm, self._ctl, self._S, self.cl.chain_consts,
                self._cs)

    @property
    def reference(self):
        """The task at the last tick: a :class:`tvic.controllers.ReferenceRecord` (``qd``,
        ``dqd``, ``ddqd`` [rad, rad/s, rad/s^2], ``K``, ``dK``, ``D``); copies."""
        r = self._g.ref
        return type(r)(*(a.copy() for a in r))

    @property
    def torque_command(self) -> np.ndarray:
        """The torque the controller commanded at the last tick, before the actuation chain
        [Nm], shape (n,) (a copy)."""
        return self._S.tau_cmd.copy()

    def _vector(self, name, value, buf):
        """``value`` itself when it is a finite contiguous float64 vector of length n (the
        common case, e.g. MuJoCo's ``qpos``), else validated and copied into ``buf``."""
        if (type(value) is np.ndarray and value.dtype == np.float64 and value.shape == buf.shape
                and value.flags.c_contiguous and math.isfinite(sum(value.tolist()))):
            return value
        buf[:] = V.array(name, value, buf.shape)
        return buf

    @property
    def state(self) -> np.ndarray:
        """The controller state (a copy)."""
        return self._S.x.copy()

    @property
    def counters(self) -> dict:
        return counters_dict(self._cs.counts, self.cl.chain)

    def tick(self, t: float, q, dq, ddq=None) -> np.ndarray:
        """One control period at time ``t`` from the measured ``(q, dq)`` (and the last
        acceleration, for acceleration-feedback laws): the torque to apply until the next
        tick, shape (n,) [Nm].

        Raises
        ------
        NumericalError
            When the controller stops or too many packets were dropped.
        """
        q = self._vector("q", q, self._q)
        dq = self._vector("dq", dq, self._dq)
        a = self._zero if ddq is None else self._vector("ddq", ddq, self._a)
        t = t if type(t) is float and math.isfinite(t) else V.scalar("t", t)
        if self._entry:
            ev, tk, g_args, t_args = self._entry
            ev(*g_args, t)
            st = tk(*t_args, t, q, dq, self._S.x, a, self.period)
        else:
            E.eval_slot(self.cl.T, self._g, t)
            st = E.tick(self._Cm, self._ctl, self._g, self._S, self.cl.chain_consts, self._cs,
                        t, q, dq, self._S.x, a, self.period)
            if self._entry is None:
                # the first tick went through the dispatchers (compiling or loading the
                # code); the next ones call the entry points
                ep = self._resolve_entry_points()
                self._entry = (*ep, (self.cl.T, self._g), (self._Cm, self._ctl, self._g,
                               self._S, self.cl.chain_consts, self._cs)) if ep else False
        if st != E.OK:
            from ..errors import NumericalError

            self._S.info[0], self._S.info[1] = st, 0
            raise NumericalError(failure_message(self._S, 0.0, self.cl.plant, self.cl.controller))
        return self._S.tau_hold.copy()
