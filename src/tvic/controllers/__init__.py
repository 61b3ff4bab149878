r"""Controllers: pure functions of ``(t, q, dq, reference, state)``.

A controller is a frozen dataclass of constant parameters. Calling it,

>>> out = controller(t, q, dq, ref, state)          # doctest: +SKIP

returns a :class:`ControlOutput` with the torque, the derivative of its internal state
(the adaptive estimate for MRAC; empty otherwise) and diagnostics. A controller never holds
a simulator, never stores state between calls and never returns a non-finite torque (it
raises :class:`tvic.errors.NumericalError` instead).

The arithmetic of every law lives once, in :mod:`tvic.controllers.laws`; these classes
evaluate the model (any :class:`~tvic.models.ManipulatorModel`, Pinocchio included) and
call those kernels. The compiled loop for analytic models calls the same kernels.
"""
from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from ..errors import NumericalError, ValidationError
from ..models.base import ManipulatorModel
from ..profiles import Profile, as_profile
from . import laws
from .. import _nb

__all__ = ["Reference", "ImpedanceTask", "ControlOutput", "MRAC", "ModelBased",
           "comparison_controller", "CONTROLLERS"]


_TLS = threading.local()  # per-thread scratch buffers of the controllers


class Reference(NamedTuple):
    """The task evaluated at one time: desired motion and impedance."""

    qd: np.ndarray      #: desired position, shape (n,) [rad]
    dqd: np.ndarray     #: desired velocity, shape (n,) [rad/s]
    ddqd: np.ndarray    #: desired acceleration, shape (n,) [rad/s^2]
    K: np.ndarray       #: stiffness K(t), shape (n, n) [Nm/rad]
    dK: np.ndarray      #: K'(t), shape (n, n) [Nm/rad/s]
    D: np.ndarray | None  #: damping D(t) if the task prescribes one, (n, n) [Nm s/rad]


@dataclass(frozen=True, eq=False)
class ImpedanceTask:
    """Desired trajectory and target impedance ``H e'' + D(t) e' + K(t) e = tau_e`` (2).

    Parameters
    ----------
    trajectory : Profile, shape (n,)
        Desired joint positions q_d(t) [rad] (exact first and second derivatives).
    stiffness : Profile or array, shape (n, n)
        K(t) [Nm/rad], symmetric positive definite.
    damping : Profile or array, shape (n, n), optional
        D(t) [Nm s/rad] for the model-based law; the MRAC law with Theorem 2 gains fixes
        its own damping (32).
    """

    trajectory: Profile
    stiffness: Profile
    damping: Profile | None = None

    def __post_init__(self):
        if not isinstance(self.trajectory, Profile) or len(self.trajectory.shape) != 1:
            raise ValidationError("trajectory", "a vector Profile", self.trajectory)
        n = self.trajectory.shape[0]
        object.__setattr__(self, "stiffness", as_profile("stiffness", self.stiffness, (n, n)))
        if self.damping is not None:
            object.__setattr__(self, "damping", as_profile("damping", self.damping, (n, n)))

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

    def reference_buffer(self):
        """``(ref, fill)``: a :class:`Reference` of new arrays and ``fill(t)``, which
        overwrites them in place with the task at ``t`` (float, [s]) and allocates nothing.
        Simulators use it at every RK4 stage; copy what you keep."""
        n = self.n_dof
        z = np.zeros
        ref = Reference(z(n), z(n), z(n), z((n, n)), z((n, n)),
                        None if self.damping is None else z((n, n)))
        f1 = self.trajectory.signal.evaluator(ref.qd, ref.dqd, ref.ddqd)
        f2 = self.stiffness.signal.evaluator(ref.K, ref.dK, z((n, n)))
        if self.damping is None:
            def fill(t):
                f1(t)
                f2(t)
        else:
            f3 = self.damping.signal.evaluator(ref.D, z((n, n)), z((n, n)))

            def fill(t):
                f1(t)
                f2(t)
                f3(t)
        return ref, fill

    def reference(self, t: float) -> Reference:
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
    D: np.ndarray              #: damping of the target closed loop, shape (n, n)


def _check_finite(name, x, labels):
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        j = int(bad[0])
        raise NumericalError(f"{name} of {labels[j] if j < len(labels) else j} (index {j}) is not finite")
    return x


@dataclass(frozen=True, eq=False)
class MRAC:
    r"""MRAC time-varying impedance controller (paper Theorems 1 and 2).

    Law:

    .. math::

        s = \dot e + \Lambda e,\quad \dot q_r = \dot q_d - \Lambda e,\quad
        \tau_a = Y(q, \dot q, \dot q_r, \ddot q_r)\hat\rho - K_D s\quad(10),\qquad
        \dot{\hat\rho} = -\Gamma^{-1} Y^T s\quad(11),

    with the Theorem 2 gains :math:`\Lambda = \gamma M^{-1}`,
    :math:`K_D = K(t) M/\gamma - C` (27), which make the closed loop
    :math:`M\ddot e + D(t)\dot e + K(t) e = Y\tilde\rho\ (+\tau_e)`,
    :math:`D = \gamma I + K(t) M/\gamma` (31), (32) (exact when the
    :math:`\dot\Lambda` term is dropped; with it the closed loop gains
    :math:`-M\dot\Lambda e` but Theorem 1's identity becomes exact).

    Theorem 1 (``V = 1/2(s^T M s + rho~^T Gamma rho~)``, ``V' = -s^T K_D s``) needs ``K_D``
    positive definite; the gains above do not guarantee it for anisotropic K(t) and
    non-diagonal M. ``kd_min_eig`` in the output reports it at every call.

    Parameters
    ----------
    model : ManipulatorModel
        Model structure whose regressor Y is adapted (parameter count p).
    gamma : float
        Theorem 2 coefficient, > 0.
    Gamma : float or array, shape (p, p)
        Adaptation weight, symmetric positive definite (a float means ``Gamma I``).
    gain_rho : array, shape (p,), optional
        Parameters of the model used in the gains (27): the true ones (the paper's
        simulation), a nominal guess (the realistic case), or None to use the current
        estimate rho_hat, guarded by ``mass_floor``.
    include_lambda_dot : bool
        Use the exact ``q_r'' = q_d'' - Lambda e' - Lambda' e`` (default) or drop
        ``Lambda'`` as the proof of Theorem 2 does.
    force_compensation : bool
        Law (36): subtract the measured external torque.
    adapt : bool
        Integrate (11); False freezes rho_hat.
    mass_floor : float
        With estimate-based gains, the smallest eigenvalue enforced on M(q; rho_hat)
        [kg m^2] (rho_hat(0) = 0 makes it singular).

    Notes
    -----
    With estimate-based gains, ``Lambda' `` uses ``M' = C + C^T`` at rho_hat and leaves out
    the term ``M(q; rho_hat')`` from the changing estimate (and the floor's shift), so
    Theorem 1's identity then holds only approximately; with fixed ``gain_rho`` it is exact.
    """

    model: ManipulatorModel
    gamma: float
    Gamma: np.ndarray
    gain_rho: np.ndarray | None = None
    include_lambda_dot: bool = True
    force_compensation: bool = False
    adapt: bool = True
    mass_floor: float = 1e-2
    name: str = "mrac"

    def __post_init__(self):
        if not isinstance(self.model, ManipulatorModel):
            raise ValidationError("model", "a ManipulatorModel", self.model)
        p = self.model.n_params
        object.__setattr__(self, "gamma", V.scalar("gamma", self.gamma, positive=True))
        G = self.Gamma
        if np.ndim(G) == 0:
            g = V.scalar("Gamma", G, positive=True)
            G = g * np.eye(p)
        object.__setattr__(self, "Gamma", V.spd("Gamma", G, p))
        if self.gain_rho is not None:
            object.__setattr__(self, "gain_rho", V.array("gain_rho", self.gain_rho, (p,)))
        object.__setattr__(self, "mass_floor", V.scalar("mass_floor", self.mass_floor, positive=True))
        object.__setattr__(self, "_Ginv", np.ascontiguousarray(np.linalg.inv(self.Gamma)))
        object.__setattr__(self, "_gdiag", bool(np.count_nonzero(self.Gamma - np.diag(np.diag(self.Gamma))) == 0))

    @classmethod
    def paper(cls, model: ManipulatorModel, **kw) -> "MRAC":
        """Table 2: gamma = 0.04, Gamma = 80 I, gains from the true model."""
        kw.setdefault("gamma", 0.04)
        kw.setdefault("Gamma", 80.0)
        kw.setdefault("gain_rho", model.parameters())
        return cls(model, **kw)

    @property
    def n_state(self) -> int:
        return self.model.n_params

    @property
    def gains_from_estimate(self) -> bool:
        return self.gain_rho is None

    def initial_state(self, rho0=None) -> np.ndarray:
        """rho_hat(0), shape (p,); zeros by default (the paper's Table 1)."""
        if rho0 is None:
            return np.zeros(self.model.n_params)
        return V.array("rho0", rho0, (self.model.n_params,))

    def gain_matrices(self, q, dq, rho_hat):
        """``(M_g, C_g)`` used in the gains (27)."""
        rho = rho_hat if self.gain_rho is None else self.gain_rho
        Mg = np.ascontiguousarray(self.model._mass(q, rho))
        Cg = np.ascontiguousarray(self.model._coriolis(q, dq, rho))
        if self.gain_rho is None:
            laws.shift_to_floor(Mg, self.mass_floor, np.empty_like(Mg))
        return Mg, Cg

    def new_workspace(self) -> SimpleNamespace:
        """Scratch buffers for :meth:`step_into` (``tau``, ``rho_dot``, ``s``, ``KD`` hold the
        last result)."""
        n, p = self.model.n_dof, self.model.n_params
        z = np.zeros
        gain = None if self.gain_rho is None else self.model._bind(self.gain_rho)
        return SimpleNamespace(
            Minv=z((n, n)), work=z((n, 2 * n)), t1=z(n), t2=z(n), e=z(n), de=z(n), dqr=z(n),
            ddqr=z(n), s=z(n), KD=z((n, n)), S=z((n, n)), D=z((n, n)), tp=z(p), tau=z(n),
            rho_dot=z(p), zero=z(n), Mg=None,
            mass=None if gain is None else gain.mass,
            coriolis=None if gain is None else gain.coriolis)

    def _workspace(self):
        """Buffers reused across calls (per thread); never part of the controller's state."""
        d = getattr(_TLS, "ws", None)
        if d is None:
            d = _TLS.ws = weakref.WeakKeyDictionary()
        ws = d.get(self)
        if ws is None:
            ws = d[self] = self.new_workspace()
        return ws

    def step_into(self, q, dq, ref: Reference, rho_hat, tau_e, ws) -> None:
        """The law at one instant, results left in ``ws`` (``tau``, ``rho_dot``, ``s``,
        ``KD``, ``Mg``): the allocation-free path simulators use. ``q``, ``dq``, ``rho_hat``
        must be float64 arrays; the buffers are overwritten by the next call."""
        if ws.mass is None:
            Mg, Cg = self.gain_matrices(q, dq, rho_hat)
        else:  # the gain model bound once (layout-agnostic kernels: no contiguity copies)
            Mg = ws.mass(q)
            Cg = ws.coriolis(q, dq)
        ws.Mg = Mg
        if not laws.mrac_reference(self.gamma, self.include_lambda_dot, q, dq, ref.qd, ref.dqd,
                                    ref.ddqd, Mg, Cg, ws.Minv, ws.work, ws.t1, ws.t2, ws.e, ws.de,
                                    ws.dqr, ws.ddqr, ws.s):
            raise NumericalError("the inertia matrix used in the gains is singular or not finite")
        Y = self.model._regressor(q, dq, ws.dqr, ws.ddqr)
        if not laws.mrac_output(self.gamma, self.adapt, self.force_compensation, ref.K, Mg, Cg,
                                 Y, rho_hat, ws.s, ws.zero if tau_e is None else tau_e,
                                 self._Ginv, self._gdiag, ws.KD, ws.tp, ws.tau, ws.rho_dot):
            _check_finite("tau_a", ws.tau, self.model.joint_names)
            _check_finite("rho_hat'", ws.rho_dot, self.model.parameter_names)

    def diagnostics_into(self, ref: Reference, ws):
        """``(lambda_min(sym K_D), D(t))`` of the last :meth:`step_into` (D from (32), left
        in ``ws.D``: the next call overwrites it)."""
        laws.theorem2_damping(self.gamma, ref.K, ws.Mg, ws.D)
        return float(_nb.sym_min_eig(ws.KD, ws.S)), ws.D

    def __call__(self, t, q, dq, ref: Reference, state, tau_e=None,
                 diagnostics: bool = True) -> ControlOutput:
        """The law at one instant.

        ``diagnostics=False`` skips ``D(t)`` and the K_D eigenvalue (``ControlOutput.D`` is
        then None and ``kd_min_eig`` NaN): simulators ask for them at logged samples only.
        """
        ws = self._workspace()
        te = None if tau_e is None else np.asarray(tau_e, dtype=float)
        self.step_into(np.asarray(q, dtype=float), np.asarray(dq, dtype=float), ref,
                       np.asarray(state, dtype=float), te, ws)
        kdmin, D = self.diagnostics_into(ref, ws) if diagnostics else (float("nan"), None)
        return ControlOutput(ws.tau.copy(), ws.rho_dot.copy(), None, ws.s.copy(), kdmin,
                             None if D is None else D.copy())

    def lyapunov(self, q, dq, ref: Reference, state, M_plant, rho_true, out: ControlOutput) -> float:
        """Theorem 1's V at this instant (needs the plant's M and true rho)."""
        err = np.ascontiguousarray(state - rho_true)
        return float(laws.mrac_lyapunov(out.s, np.ascontiguousarray(M_plant), err, self.Gamma,
                                         self._gdiag, np.empty(len(q)), np.empty(len(err))))


@dataclass(frozen=True, eq=False)
class ModelBased:
    r"""Model-based time-varying impedance law (4) (Kronander-Billard, Lemma 1).

    .. math::

        \tau_a = \hat M \ddot q_d + \hat C \dot q_d + \hat N + (\hat M - H)\ddot e
                 + (\hat C - D(t))\dot e - K(t) e ,

    which with an exact model (:math:`\hat\cdot` = true) and ideal acceleration feedback
    yields the target (2), :math:`H\ddot e + D(t)\dot e + K(t) e = \tau_e`. Stable under
    the state-independent conditions (3) (see :mod:`tvic.certificates`).

    The acceleration term is returned as ``acc_gain`` ``A = M^ - H``; the simulator solves
    the algebraic loop exactly (continuous control) or uses the last measured acceleration
    (sampled control).

    Parameters
    ----------
    model : ManipulatorModel
        Model structure of M^, C^, N^.
    model_rho : array, shape (p,)
        Parameters of the law's model (true: Lemma 1; zeros: no model at all).
    H : array, shape (n, n), optional
        Constant target inertia, SPD. None means ``H = M^(q)`` (Remark 5, no acceleration
        feedback needed).
    damping_gamma : float, optional
        If set, ``D(t) = gamma I + K(t) M(q; damping_rho) / gamma`` (32); otherwise the
        task's damping profile is used.
    damping_rho : array, shape (p,), optional
        Parameters of M in (32); default ``model_rho``.
    alpha : float
        The alpha of conditions (3), used for the logged Lyapunov function of Remark 1.
    """

    model: ManipulatorModel
    model_rho: np.ndarray
    H: np.ndarray | None = None
    damping_gamma: float | None = None
    damping_rho: np.ndarray | None = None
    alpha: float = 1.0
    name: str = "model_based"

    def __post_init__(self):
        if not isinstance(self.model, ManipulatorModel):
            raise ValidationError("model", "a ManipulatorModel", self.model)
        n, p = self.model.n_dof, self.model.n_params
        object.__setattr__(self, "model_rho", V.array("model_rho", self.model_rho, (p,)))
        if self.H is not None:
            object.__setattr__(self, "H", V.spd("H", self.H, n))
        if self.damping_gamma is not None:
            object.__setattr__(self, "damping_gamma",
                               V.scalar("damping_gamma", self.damping_gamma, positive=True))
            dr = self.model_rho if self.damping_rho is None else self.damping_rho
            object.__setattr__(self, "damping_rho", V.array("damping_rho", dr, (p,)))
        object.__setattr__(self, "alpha", V.scalar("alpha", self.alpha, positive=True))

    @property
    def n_state(self) -> int:
        return 0

    def initial_state(self, rho0=None) -> np.ndarray:
        return np.zeros(0)

    def _damping(self, q, ref: Reference) -> np.ndarray:
        if self.damping_gamma is not None:
            D = np.empty((len(q), len(q)))
            M = np.ascontiguousarray(self.model._mass(q, self.damping_rho))
            laws.theorem2_damping(self.damping_gamma, np.ascontiguousarray(ref.K), M, D)
            return D
        if ref.D is None:
            raise ValidationError("task.damping", "a damping profile D(t) (or damping_gamma)", None)
        return np.ascontiguousarray(ref.D)

    def __call__(self, t, q, dq, ref: Reference, state, tau_e=None,
                 diagnostics: bool = True) -> ControlOutput:
        n = self.model.n_dof
        q = np.ascontiguousarray(q, dtype=float)
        dq = np.ascontiguousarray(dq, dtype=float)
        Mh = np.ascontiguousarray(self.model._mass(q, self.model_rho))
        Ch = np.ascontiguousarray(self.model._coriolis(q, dq, self.model_rho))
        Nh = np.ascontiguousarray(self.model._gravity(q, self.model_rho))
        H = Mh if self.H is None else self.H
        D = self._damping(q, ref)
        tau0, A = np.empty(n), np.empty((n, n))
        laws.model_based_law(q - ref.qd, dq - ref.dqd, np.ascontiguousarray(ref.dqd),
                              np.ascontiguousarray(ref.ddqd), np.ascontiguousarray(ref.K), D, H,
                              Mh, Ch, Nh, tau0, A)
        return ControlOutput(_check_finite("tau_a", tau0, self.model.joint_names), np.zeros(0),
                             None if self.H is None else A, None, float("nan"), D)

    def lyapunov(self, q, dq, ref: Reference, state, M_plant, rho_true, out: ControlOutput) -> float:
        """Remark 1's V with this controller's H (``M^(q)`` when H is None) and alpha."""
        H = self.H if self.H is not None else np.ascontiguousarray(self.model._mass(q, self.model_rho))
        return float(laws.remark1_lyapunov(self.alpha, q - ref.qd, dq - ref.dqd, H,
                                            np.ascontiguousarray(ref.K), out.D))


def comparison_controller(model: ManipulatorModel, gamma: float = 0.04, damping_rho=None,
                          model_rho=None, alpha: float = 1.0) -> ModelBased:
    """The paper's comparison controller ("He et al. 2020") as SPEC section 4 reads it.

    Law (4) with ``H = M^``, the damping (32) ``D(t) = gamma I + K(t) M / gamma`` (M from
    ``damping_rho``, default the model's own, i.e. true, parameters), and the same zero
    initial parameters as the MRAC controller without adaptation, so that
    ``tau_a = -D(t) e' - K(t) e``. This is an assumption: the paper gives no details.
    """
    p = model.n_params
    return ModelBased(model, np.zeros(p) if model_rho is None else model_rho, H=None,
                      damping_gamma=gamma,
                      damping_rho=model.parameters() if damping_rho is None else damping_rho,
                      alpha=alpha, name="comparison")


#: Registry of controller constructors by name (scenario files refer to these).
CONTROLLERS = {
    "mrac": MRAC,
    "model_based": ModelBased,
    "comparison": comparison_controller,
}
