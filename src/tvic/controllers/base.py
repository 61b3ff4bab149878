r"""The controller protocol, the task, and the registry of controller types.

A controller is a frozen dataclass of constants. It is a pure function of
``(t, q, dq, reference, state)``: calling it returns a :class:`ControlOutput` with the
torque and the derivative of its internal state (the adaptive estimate for MRAC). It never
holds a simulator, never keeps state between calls and never returns a non-finite torque.

Each controller type compiles itself. :meth:`Controller.compiled` returns a
:class:`CompiledController`: the type's compiled ``step`` and ``diag`` functions and its
constants as a typed record (a named tuple of scalars and C-contiguous arrays). The engine
(:mod:`tvic.simulation`) calls ``step`` through :mod:`tvic._dispatch`, which numba resolves
from the class of the constants record when it compiles the loop, and knows nothing of what
the record holds. Named tuples were chosen over jitclasses and structrefs:
numba types them structurally, so the loop that receives them is compiled once per
controller type and *cached on disk* (a jitclass cannot be cached, a structref needs a type
class of its own per controller), and they read like the frozen dataclasses they mirror.

The compiled functions' signatures (``c`` the constants record, ``w`` the controller's
scratch record, ``md, mw`` the model's constant data and scratch of
:class:`tvic.models.base.CompiledModel` (the model's dynamics are called through
:mod:`tvic._dispatch`, ``D.mass(md, mw, q, rho, M)`` and so on), ``ref`` a :class:`ReferenceRecord`)::

    status = step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx)
    diag(c, w, md, mw, q, dq, ref, x, M_plant, rho_plant, out)

``step`` writes the torque ``tau`` (n,), the acceleration-feedback gain ``A`` (n, n) of
``tau_applied = tau + A q''`` (zeros for laws without acceleration feedback) and the state
derivative ``dx``, and returns :data:`OK` or an error code (:data:`STATUS_MESSAGES`).
``diag``, called right after ``step`` at the same arguments, writes the logged diagnostics
into ``out`` (flat, :data:`DIAG_FIELDS` order): ``s`` (n), ``V``, ``kd_min_eig``, ``D`` (n*n).

Adding a controller type is one module (its dataclass, record, ``step`` and ``diag``) and
one :func:`register` entry; :mod:`tvic.controllers.comparison` is the worked example.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from .. import _validate as V
from ..errors import NumericalError, ValidationError
from ..profiles import Profile, as_profile

__all__ = ["check_spd_profile", "Reference", "ReferenceRecord", "ImpedanceTask", "ControlOutput", "Controller",
           "CompiledController", "register", "controller_type", "CONTROLLERS",
           "OK", "SINGULAR_GAIN", "NONFINITE_INPUT", "NONFINITE_OUTPUT", "STATUS_MESSAGES",
           "DIAG_FIELDS"]

#: Status codes of a compiled ``step``.
OK, SINGULAR_GAIN, NONFINITE_INPUT, NONFINITE_OUTPUT = 0, 1, 2, 3
STATUS_MESSAGES = {
    SINGULAR_GAIN: "the inertia matrix used in the gains is singular",
    NONFINITE_INPUT: "the model matrices used in the law are not finite (the state has diverged)",
    NONFINITE_OUTPUT: "the torque or the state derivative is not finite",
}
#: Order of the diagnostics a ``diag`` function writes (sizes for n joints).
DIAG_FIELDS = (("s", "n"), ("V", "1"), ("kd_min_eig", "1"), ("D", "n*n"))


class Reference(NamedTuple):
    """The task evaluated at one time: desired motion and impedance."""

    qd: np.ndarray      #: desired position, shape (n,) [rad]
    dqd: np.ndarray     #: desired velocity, shape (n,) [rad/s]
    ddqd: np.ndarray    #: desired acceleration, shape (n,) [rad/s^2]
    K: np.ndarray       #: stiffness K(t), shape (n, n) [Nm/rad]
    dK: np.ndarray      #: K'(t), shape (n, n) [Nm/rad/s]
    D: np.ndarray | None  #: damping D(t) if the task prescribes one, (n, n) [Nm s/rad]


class ReferenceRecord(NamedTuple):
    """The compiled form of a :class:`Reference`: every field an array (``D`` zeros when the
    task prescribes none). Engines fill it in place at every stage time."""

    qd: np.ndarray
    dqd: np.ndarray
    ddqd: np.ndarray
    K: np.ndarray
    dK: np.ndarray
    D: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "ReferenceRecord":
        z = np.zeros
        return cls(z(n), z(n), z(n), z((n, n)), z((n, n)), z((n, n)))

    @classmethod
    def of(cls, ref: Reference) -> "ReferenceRecord":
        n = len(ref.qd)
        c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        D = np.zeros((n, n)) if ref.D is None else c(ref.D)
        return cls(c(ref.qd), c(ref.dqd), c(ref.ddqd), c(ref.K), c(ref.dK), D)


def check_spd_profile(name: str, profile: Profile, t_end: float | None = None,
                      n_samples: int = 2001) -> None:
    """Refuse a matrix profile that is not symmetric positive definite: Cholesky of its
    symmetric part at every breakpoint (both sides) and on ``n_samples`` times over
    ``[0, t_end]`` (default: the last breakpoint plus 2 s), and symmetry to 1e-9 relative.

    Raises
    ------
    ValidationError
        Naming ``name``, the first failing time and the reason.
    """
    bps = profile.breakpoints
    end = float(t_end) if t_end is not None else (float(bps.max()) + 2.0 if bps.size else 2.0)
    # the check is a function of the profile's signal (the one evaluator of every profile,
    # tvic.profiles.Signal), the end and the grid: a passed check is remembered by content,
    # so a sweep's runs, which rebuild equal tasks, check each schedule once
    sig = profile.signal
    key = (tuple(sig.shape), end, int(n_samples)) + tuple(
        (a.shape, a.tobytes()) for a in (sig.breaks, sig.origins, sig.poly, sig.sins))
    if key in _SPD_PASSED:
        return
    ts = np.concatenate([np.linspace(0.0, end, n_samples), bps, np.nextafter(bps, np.inf)])
    ts = np.unique(ts[(ts >= 0) & np.isfinite(ts)])
    vals = profile.sample(ts)
    scale = np.maximum(1.0, np.abs(vals).max(axis=(1, 2)))
    asym = np.abs(vals - np.swapaxes(vals, 1, 2)).max(axis=(1, 2))
    bad = np.flatnonzero(asym > 1e-9 * scale)
    if bad.size:
        k = int(bad[0])
        raise ValidationError(name, "a symmetric matrix at every time", f"asymmetric at t = "
                              f"{ts[k]:.6g} s: {vals[k].tolist()}")
    try:
        np.linalg.cholesky(vals)  # the whole stack at once
    except np.linalg.LinAlgError:
        lam = np.linalg.eigvalsh(0.5 * (vals + np.swapaxes(vals, 1, 2)))[:, 0]
        k = int(np.argmin(lam))
        raise ValidationError(name, "a positive-definite matrix at every time",
                              f"smallest eigenvalue {lam[k]:.4g} at t = {ts[k]:.6g} s") from None
    if len(_SPD_PASSED) >= 1024:
        _SPD_PASSED.clear()
    _SPD_PASSED.add(key)


#: Keys of the passed :func:`check_spd_profile` checks (bounded; see there).
_SPD_PASSED: set = set()


@dataclass(frozen=True, eq=False)
class ImpedanceTask:
    """Desired trajectory and target impedance ``H e'' + D(t) e' + K(t) e = tau_e`` (2).

    Parameters
    ----------
    trajectory : Profile, shape (n,)
        Desired joint positions q_d(t) [rad] (exact first and second derivatives).
    stiffness : Profile or array, shape (n, n)
        K(t) [Nm/rad], symmetric positive definite (checked at its breakpoints and on a
        grid of samples, :func:`check_spd_profile`).
    damping : Profile or array, shape (n, n), optional
        D(t) [Nm s/rad] for the model-based law, symmetric positive definite; the MRAC law
        with Theorem 2 gains fixes its own damping (32).
    """

    trajectory: Profile
    stiffness: Profile
    damping: Profile | None = None

    def __post_init__(self):
        if not isinstance(self.trajectory, Profile) or len(self.trajectory.shape) != 1:
            raise ValidationError("trajectory", "a vector Profile", self.trajectory)
        n = self.trajectory.shape[0]
        K = as_profile("stiffness", self.stiffness, (n, n))
        check_spd_profile("stiffness", K)
        object.__setattr__(self, "stiffness", K)
        if self.damping is not None:
            D = as_profile("damping", self.damping, (n, n))
            check_spd_profile("damping", D)
            object.__setattr__(self, "damping", D)

    @property
    def n_dof(self) -> int:
        return self.trajectory.shape[0]

    @property
    def breakpoints(self) -> np.ndarray:
        """Union of the breakpoints of the trajectory, K(t) and D(t) [s]."""
        parts = [self.trajectory.breakpoints, self.stiffness.breakpoints]
        if self.damping is not None:
            parts.append(self.damping.breakpoints)
        return np.unique(np.concatenate(parts))

    def reference(self, t: float) -> Reference:
        """The task at ``t`` [s] (new arrays)."""
        qd, dqd, ddqd = self.trajectory.evaluate(t)
        K, dK, _ = self.stiffness.evaluate(t)
        D = self.damping(t) if self.damping is not None else None
        return Reference(qd, dqd, ddqd, K, dK, D)


class ControlOutput(NamedTuple):
    """What a controller returns at one instant."""

    tau: np.ndarray            #: torque, shape (n,) [Nm]; with acc_gain: tau0 (see below)
    dstate: np.ndarray         #: derivative of the controller state, shape (n_state,)
    acc_gain: np.ndarray | None  #: A in ``tau = tau0 + A q''`` (acceleration feedback), or None
    s: np.ndarray | None       #: sliding variable s = dq - dqr (MRAC), shape (n,) [rad/s]
    kd_min_eig: float          #: smallest eigenvalue of sym(K_D) (MRAC) or NaN
    D: np.ndarray | None       #: damping of the target closed loop, shape (n, n)
    V: float = float("nan")    #: the controller's Lyapunov function (needs the plant)


class CompiledController(NamedTuple):
    """A controller in the form the compiled engine runs (:meth:`Controller.compiled`)."""

    step: tuple          #: ``(step,)``: the compiled step, a first-class function
    diag: tuple          #: ``(diag,)``: the compiled diagnostics
    consts: object       #: the constants record (named tuple)
    make_work: Callable  #: ``make_work()`` -> a new scratch record (one per run and thread)
    n_state: int         #: length of the controller state x
    acc_feedback: bool   #: whether ``A`` can be non-zero (law (4) with a constant H)


def write_diag(out, s, has_s, V, kd, D):
    """The diagnostics block of a ``diag`` function: ``out = (s or NaN (n), V, kd, D (n*n))``
    (compiled, inlined into the types' ``diag``)."""
    n = D.shape[0]
    for i in range(n):
        out[i] = s[i] if has_s else np.nan
    out[n] = V
    out[n + 1] = kd
    for i in range(n):
        for j in range(n):
            out[n + 2 + i * n + j] = D[i, j]


def _inline(f):
    import numba as nb

    return nb.njit(cache=True, error_model="numpy", _nrt=False, inline="always")(f)


write_diag = _inline(write_diag)


# --- compilation of a type's step and diag for concrete record types -------------------
_COMPILED: dict = {}


def compile_for(pyfunc, arg_values, restype):
    """``pyfunc`` compiled eagerly (numba, ``cache=True``, no reference counting) for the
    types of ``arg_values``, as a one-element tuple (numba types it as a first-class
    function, so loops that receive it stay cacheable). Memoised per signature."""
    import numba as nb

    # numba's typeof of records of arrays costs about 70 us per argument: a run's records
    # are first looked up by a cheaper fingerprint that tells apart everything typeof does
    fkey = (pyfunc, restype, tuple(_fingerprint(a) for a in arg_values))
    f = _BY_FINGERPRINT.get(fkey)
    if f is not None:
        return f
    sig = restype(*(nb.typeof(a) for a in arg_values))
    key = (pyfunc, str(sig))
    f = _COMPILED.get(key)
    if f is None:
        f = _COMPILED[key] = (nb.njit(sig, cache=True, error_model="numpy", _nrt=False)(pyfunc),)
    _BY_FINGERPRINT[fkey] = f
    return f


_BY_FINGERPRINT: dict = {}


def _fingerprint(v):
    """What numba's type of ``v`` depends on, for the records a controller passes: arrays by
    dimension, dtype, layout, alignment and writability; tuples by class and items; numbers
    and booleans by Python type; anything else by its numba type itself."""
    if isinstance(v, np.ndarray):
        f = v.flags
        return (v.ndim, v.dtype.str, f.c_contiguous, f.f_contiguous, f.aligned, f.writeable)
    if isinstance(v, tuple):
        return (type(v),) + tuple(_fingerprint(x) for x in v)
    if type(v) is int:  # numba: int64, or uint64 beyond its range
        return (int, -2**63 <= v < 2**63)
    if type(v) in (bool, float, np.bool_, np.int64, np.float64):
        return type(v)
    import numba as nb

    return nb.typeof(v)


class Controller:
    """Base class of the controller types (frozen dataclasses with a ``model`` field).

    A subclass provides ``name``, ``n_state``, ``acc_feedback``, :meth:`consts` (its typed
    record), :meth:`new_work` (its scratch record) and the pure Python functions
    ``_step`` and ``_diag`` (compiled on first use, see the module docstring). This class
    gives every type the same call, workspace and compilation.
    """

    acc_feedback = False
    _step = None
    _diag = None

    @property
    def n_state(self) -> int:
        return 0

    def initial_state(self, rho0=None) -> np.ndarray:
        """The controller state at t = 0, shape (n_state,)."""
        return np.zeros(0)

    def consts(self):
        raise NotImplementedError

    def new_work(self):
        raise NotImplementedError

    def compiled(self) -> CompiledController:
        """The compiled form (built once per controller object; compiled functions are
        shared by every controller of the type and cached on disk)."""
        cc = self.__dict__.get("_cc")
        if cc is None:
            c, _, _ = self.engine_parts()
            cm, w = self.model.compiled(), self.new_work()
            n = self.model.n_dof
            args = (c, w, cm.data, cm.make_work(), 0.0, np.zeros(n), np.zeros(n),
                    ReferenceRecord.empty(n), np.zeros(self.n_state), np.zeros(n), np.zeros(n),
                    np.zeros((n, n)), np.zeros(self.n_state))
            import numba as nb

            step = compile_for(type(self)._step, args, nb.int64)
            dargs = args[:4] + args[5:9] + (np.zeros((n, n)), np.zeros(self.model.n_params),
                                             np.zeros(n + 2 + n * n))
            diag = compile_for(type(self)._diag, dargs, nb.void)
            cc = CompiledController(step, diag, c, self.new_work, self.n_state, self.acc_feedback)
            object.__setattr__(self, "_cc", cc)
        return cc

    def engine_parts(self) -> tuple:
        """``(consts, make_work, acc_feedback)``: what the engine (:mod:`tvic.simulation`)
        runs, the type registered with :mod:`tvic._dispatch`. Built once per controller
        object; unlike :meth:`compiled` it compiles nothing for Python calls (the engine
        reaches the type's ``step`` through the dispatch, and a sweep builds a controller
        per run: this saved about 50 us per run)."""
        ep = self.__dict__.get("_ep")
        if ep is None:
            if self.model.compiled() is None:
                raise ValidationError("controller.model", "a model with compiled dynamics "
                                      "(ManipulatorModel.compiled())", self.model)
            c = self.consts()
            from .._dispatch import register_controller

            register_controller(type(c), type(self)._step, type(self)._diag)
            ep = (c, self.new_work, bool(self.acc_feedback))
            object.__setattr__(self, "_ep", ep)
        return ep

    def new_workspace(self):
        """Scratch for :meth:`__call__` (``work=``): the controller's and its model's
        records. Reuse it across calls to avoid allocating; never share it between threads."""
        return self.new_work(), self.model.compiled().make_work()

    def __call__(self, t, q, dq, ref: Reference, state, tau_e=None, diagnostics: bool = True,
                 work=None, M_plant=None, rho_plant=None) -> ControlOutput:
        """The law at one instant, through the compiled step the engine runs.

        Parameters
        ----------
        t : float
            Time [s].
        q, dq : array, shape (n,)
            Joint position [rad] and velocity [rad/s].
        ref : Reference
            The task at ``t`` (:meth:`ImpedanceTask.reference`).
        state : array, shape (n_state,)
            Controller state (rho_hat for MRAC).
        tau_e : array, shape (n,), optional
            Measured external torque (law (36)); zeros if omitted.
        diagnostics : bool
            Also return ``D`` and ``kd_min_eig`` (and ``V`` when ``M_plant`` and
            ``rho_plant``, the plant's M and true parameters, are given); ``s`` is always
            returned (None for laws without one).
        work : optional
            A workspace from :meth:`new_workspace`, reused.

        Raises
        ------
        NumericalError
            When the law cannot produce a finite torque (singular gain inertia, non-finite
            inputs).
        """
        n = self.model.n_dof
        cc = self.compiled()
        cm = self.model.compiled()
        w, mw = self.new_workspace() if work is None else work
        # non-finite states are the law's to refuse (NumericalError), as in the engine
        q = V.array("q", q, (n,), finite=False)
        dq = V.array("dq", dq, (n,), finite=False)
        x = (V.array("state", state, (self.n_state,), finite=False) if self.n_state
             else np.zeros(0))
        te = np.zeros(n) if tau_e is None else V.array("tau_e", tau_e, (n,))
        rr = ReferenceRecord.of(ref)
        tau, A, dx = np.zeros(n), np.zeros((n, n)), np.zeros(self.n_state)
        st = cc.step[0](cc.consts, w, cm.data, mw, float(t), q, dq, rr, x, te, tau, A, dx)
        if st != OK:
            raise NumericalError(STATUS_MESSAGES.get(st, f"status {st}"))
        Mp = np.zeros((n, n)) if M_plant is None else np.ascontiguousarray(M_plant, dtype=float)
        rp = (np.zeros(self.model.n_params) if rho_plant is None
              else np.ascontiguousarray(rho_plant, dtype=float))
        out = np.zeros(n + 2 + n * n)
        cc.diag[0](cc.consts, w, cm.data, mw, q, dq, rr, x, Mp, rp, out)
        s = None if np.all(np.isnan(out[:n])) else out[:n].copy()
        kd, D, Vv = float("nan"), None, float("nan")
        if diagnostics:
            kd = float(out[n + 1])
            D = out[n + 2:].reshape(n, n).copy()
            if M_plant is not None and rho_plant is not None:
                Vv = float(out[n])
        return ControlOutput(tau, dx, A if self.acc_feedback else None, s, kd, D, Vv)


# --- registry --------------------------------------------------------------------------
#: Controller constructors by type name (scenario files refer to these).
CONTROLLERS: dict = {}


def register(name: str):
    """Class or function decorator: make a controller type (or a named configuration of
    one) available under ``name`` to scenario files and :func:`controller_type`."""
    def deco(obj):
        if name in CONTROLLERS:
            raise ValueError(f"controller type {name!r} is registered twice")
        CONTROLLERS[name] = obj
        return obj
    return deco


def controller_type(name: str):
    """The registered constructor ``name``; a misspelling gets a suggestion."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), list(CONTROLLERS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValidationError("controller type", f"one of {sorted(CONTROLLERS)}{hint}",
                              name) from None
