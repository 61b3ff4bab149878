r"""The MRAC time-varying impedance controller of Liang et al. (2022), Theorems 1 and 2.

Law (paper (6), (7), (10), (11)):

.. math::

    s = \dot e + \Lambda e = \dot q - \dot q_r,\qquad \dot q_r = \dot q_d - \Lambda e,

    \tau_a = Y(q, \dot q, \dot q_r, \ddot q_r)\,\hat\rho - K_D s \quad (10),\qquad
    \dot{\hat\rho} = -\Gamma^{-1} Y^T s \quad (11),

with the Theorem 2 gains :math:`\Lambda = \gamma M^{-1}`, :math:`K_D = K(t) M/\gamma - C`
(27), which make the closed loop
:math:`M\ddot e + D(t)\dot e + K(t) e = Y\tilde\rho\ (+\tau_e)`,
:math:`D = \gamma I + K(t) M/\gamma` (31), (32). Law (36) (``force_compensation``) subtracts
the measured external torque.

Theorem 1: with :math:`K_D` positive definite, :math:`\Gamma` SPD and :math:`-\Lambda`
Hurwitz, :math:`V = \tfrac12(s^T M s + \tilde\rho^T\Gamma\tilde\rho)` has
:math:`\dot V = -s^T K_D s \le 0` while :math:`\tau_e = 0`. The identity holds exactly
whatever the sign of :math:`K_D` when :math:`\ddot q_r` is the true derivative of
:math:`\dot q_r` (the :math:`\dot\Lambda` term, on by default); the gains (27) do not
guarantee :math:`K_D > 0`, so the diagnostics log the smallest eigenvalue of its symmetric
part at every sample.

The arithmetic is :mod:`tvic.controllers.laws` (the one implementation); this module holds
the constants record and the compiled ``step`` and ``diag`` that call it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from .._nb import inline_kernel, sym_min_eig
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from .. import _dispatch as D
from .._static import static
from . import laws
from . import adaptation as AD
from .adaptation import Adaptation, SoftStart
from .base import (NONFINITE_INPUT, NONFINITE_OUTPUT, OK, SINGULAR_GAIN, Controller, register,
                   write_diag)

__all__ = ["MRAC", "MRACConsts"]


class MRACConsts(NamedTuple):
    """The constants of an :class:`MRAC` controller, as the compiled step reads them."""

    gamma: float            #: Theorem 2 coefficient
    Gamma: np.ndarray       #: adaptation weight, (p, p)
    Ginv: np.ndarray        #: its inverse, (p, p)
    gdiag: bool             #: Gamma is diagonal (O(p) products)
    lambda_dot: bool        #: include -Lambda' e in q_r''
    adapt: bool             #: integrate (11)
    force_comp: bool        #: law (36)
    from_estimate: bool     #: gains from rho_hat (else from gain_rho)
    gain_rho: np.ndarray    #: parameters of the gain model, (p,) (zeros if from_estimate)
    floor: float            #: smallest eigenvalue enforced on M(q; rho_hat) [kg m^2]
    # robust options (tvic.controllers.adaptation); fields of one record type, so every
    # combination runs the same compiled loop
    proj: int               #: projection kind (0 none, 1 box, 2 physical)
    lo: np.ndarray          #: box lower bounds, (p,) (-inf without projection)
    hi: np.ndarray          #: box upper bounds, (p,) (+inf without projection)
    sigma: float            #: sigma-modification leakage
    emod: float             #: e-modification gain
    dz: float               #: dead zone on |s|_2 [rad/s]
    center: np.ndarray      #: point of the leakage, (p,)
    hstep: float            #: update step of the box's discrete cap [s] (0: none)
    ramp: float             #: soft-start duration [s] (0: off)
    nbody: int              #: bodies of the physical projection (0 without it)
    jmap: np.ndarray        #: the map pi_i -> J_i as ten 4 x 4 matrices, (10, 4, 4)
    jinv: np.ndarray        #: its inverse on symmetric matrices, (10, 4, 4)
    peps: float             #: floor on the pseudo-inertias' eigenvalues
    robust: bool            #: any robust option of the update is on (else it is skipped)
    soft: bool              #: the soft start is on (ramp > 0)

    #: fields that select code paths (:mod:`tvic._static`): a specialised loop compiles
    #: only the branches its configuration takes
    STATIC = ("gdiag", "lambda_dot", "adapt", "force_comp", "from_estimate", "proj",
              "robust", "soft")


class MRACWork(NamedTuple):
    """Scratch of the MRAC step, packed in few arrays (a call then passes five array
    descriptors instead of eighteen): ``mat`` holds Mg, Cg, M^-1, K_D, a symmetric-part
    scratch and D; ``vec`` holds two temporaries, e, de, q_r', q_r'' and s; ``pv`` the
    p-vectors Y^T s, rho~, a temporary and the projected estimate; ``pj`` the 4 x 4
    scratch of the physical projection."""

    mat: np.ndarray   #: (6, n, n)
    vec: np.ndarray   #: (7, n)
    pv: np.ndarray    #: (4, p)
    Y: np.ndarray     #: (n, p)
    work: np.ndarray  #: (n, 2n)
    pj: np.ndarray    #: (7, 4, 4)


@inline_kernel
def _finite_matrix(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not np.isfinite(A[i, j]):
                return False
    return True


def _step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx):
    """Compiled step of MRAC: gains (27) at the gain model, (6), (7), (10)/(36), (11)."""
    n = q.shape[0]
    Mg, Cg, Minv, KD, S = w.mat[0], w.mat[1], w.mat[2], w.mat[3], w.mat[4]
    t1, t2, e, de, dqr, ddqr, s = w.vec[0], w.vec[1], w.vec[2], w.vec[3], w.vec[4], w.vec[5], w.vec[6]
    xe = x
    if static(c.proj) == 1:
        xe = w.pv[3]
        AD.clip_into(x, c.lo, c.hi, xe)
    elif static(c.proj) == 2:
        xe = w.pv[3]
        AD.project_bodies_into(x, c.nbody, c.jmap, c.jinv, c.peps, xe, w.pj)
    rho = xe if static(c.from_estimate) else c.gain_rho
    D.mass(md, mw, q, rho, Mg)
    D.coriolis(md, mw, q, dq, rho, Cg)
    if not (_finite_matrix(Mg) and _finite_matrix(Cg)):
        return NONFINITE_INPUT
    if static(c.from_estimate):
        laws.shift_to_floor(Mg, c.floor, S)
    if not laws.mrac_reference(c.gamma, static(c.lambda_dot), q, dq, ref.qd, ref.dqd, ref.ddqd, Mg, Cg,
                               Minv, w.work, t1, t2, e, de, dqr, ddqr, s):
        return SINGULAR_GAIN
    D.regressor(md, mw, q, dq, dqr, ddqr, w.Y)
    ok = laws.mrac_output(c.gamma, static(c.adapt), static(c.force_comp), ref.K, Mg, Cg, w.Y, xe, s, tau_e,
                          c.Ginv, static(c.gdiag), KD, w.pv[0], tau, dx)
    if static(c.adapt) and static(c.robust):
        AD.robust_update(static(c.proj), c.lo, c.hi, c.sigma, c.emod, c.dz, c.center, c.hstep,
                         c.Ginv, static(c.gdiag), x, s, dx, w.pv[2])
        if static(c.proj) == 2:
            AD.physical_update(c.nbody, c.jmap, c.jinv, c.peps, c.hstep, x, dx, w.pj)
    if static(c.soft):
        r = AD.soft_start_factor(t, c.ramp)
        for i in range(n):
            tau[i] *= r
    for i in range(n):
        for j in range(n):
            A[i, j] = 0.0
    return OK if ok else NONFINITE_OUTPUT


def _diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out):
    """s, Theorem 1's V (plant's M and true rho), lambda_min(sym K_D) and D of (32)."""
    s, tmp = w.vec[6], w.vec[0]
    rho_err, tmpp = w.pv[1], w.pv[2]
    Mg, KD, S, Dm = w.mat[0], w.mat[3], w.mat[4], w.mat[5]
    for k in range(x.shape[0]):
        rho_err[k] = x[k] - rho_p[k]
    laws.theorem2_damping(c.gamma, ref.K, Mg, Dm)
    write_diag(out, s, True, laws.mrac_lyapunov(s, Mp, rho_err, c.Gamma, static(c.gdiag), tmp, tmpp),
               sym_min_eig(KD, S), Dm)


@register("mrac")
@dataclass(frozen=True, eq=False)
class MRAC(Controller):
    r"""MRAC time-varying impedance controller (paper Theorems 1 and 2).

    Law :math:`\tau_a = Y(q, \dot q, \dot q_r, \ddot q_r)\hat\rho - K_D s` (10),
    :math:`\dot{\hat\rho} = -\Gamma^{-1}Y^T s` (11), with :math:`\Lambda = \gamma M^{-1}`
    and :math:`K_D = K(t)M/\gamma - C` (27); the target closed loop is
    :math:`M\ddot e + D(t)\dot e + K(t)e = Y\tilde\rho\ (+\tau_e)`,
    :math:`D = \gamma I + K(t)M/\gamma` (31), (32) (exact when the :math:`\dot\Lambda` term
    is dropped; with it, the closed loop gains :math:`-M\dot\Lambda e` and Theorem 1's
    identity :math:`\dot V = -s^T K_D s` becomes exact). See :mod:`tvic.controllers.mrac`.

    Parameters
    ----------
    model : ManipulatorModel
        Model structure whose regressor Y is adapted (parameter count p).
    gamma : float
        Theorem 2 coefficient, > 0 [Nm s/rad per kg m^2 ... (27)].
    Gamma : float or array, shape (p, p)
        Adaptation weight, symmetric positive definite (a float means ``Gamma I``).
    gain_rho : array, shape (p,), optional
        Parameters of the model used in the gains (27): the true ones (the paper's
        simulation), a nominal guess (the realistic case), or None to use the current
        estimate rho_hat, guarded by ``mass_floor``.
    include_lambda_dot : bool
        Use the exact ``q_r'' = q_d'' - Lambda e' - Lambda' e`` (default), with
        ``Lambda' = -gamma M^-1 (C + C^T) M^-1``, or drop ``Lambda'`` as the proof of
        Theorem 2 does.
    force_compensation : bool
        Law (36): subtract the measured external torque.
    adapt : bool
        Integrate (11); False freezes rho_hat.
    mass_floor : float
        With estimate-based gains, the smallest eigenvalue enforced on M(q; rho_hat)
        [kg m^2] (rho_hat(0) = 0 makes it singular).
    adaptation : Adaptation, optional
        Robust options of (11): box or physical projection, sigma- and e-modification,
        dead zone
        (:mod:`tvic.controllers.adaptation`; their effect on Theorem 1 in
        docs/robustness.md). Default: the plain law.
    soft_start : float
        Safe start [s]: the torque is multiplied by ``(1 - cos(pi t / T)) / 2`` for
        ``t < T``, so the first torque is zero; 0 (default) switches it off.

    Notes
    -----
    With estimate-based gains, ``Lambda'`` uses ``M' = C + C^T`` at rho_hat and leaves out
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
    adaptation: Adaptation = Adaptation()
    soft_start: float = 0.0
    name: str = "mrac"

    _step = _step
    _diag = _diag

    def __post_init__(self):
        if not isinstance(self.model, ManipulatorModel):
            raise ValidationError("model", "a ManipulatorModel", self.model)
        p = self.model.n_params
        object.__setattr__(self, "gamma", V.scalar("gamma", self.gamma, positive=True))
        G = self.Gamma
        if np.ndim(G) == 0:
            G = V.scalar("Gamma", G, positive=True) * np.eye(p)
        object.__setattr__(self, "Gamma", V.spd("Gamma", G, p))
        if self.gain_rho is not None:
            object.__setattr__(self, "gain_rho", V.array("gain_rho", self.gain_rho, (p,)))
        object.__setattr__(self, "mass_floor", V.scalar("mass_floor", self.mass_floor, positive=True))
        for f in ("include_lambda_dot", "force_compensation", "adapt"):
            if not isinstance(getattr(self, f), (bool, np.bool_)):
                raise ValidationError(f, "True or False", getattr(self, f))
        if not isinstance(self.adaptation, Adaptation):
            raise ValidationError("adaptation", "a tvic.controllers.Adaptation", self.adaptation)
        self.adaptation.arrays(p)  # checks the shapes against p
        if self.adaptation.projection == "box" and not self.Gamma_is_diagonal:
            raise ValidationError("adaptation.projection", "a diagonal Gamma with the box "
                                  "projection (the clip is the Gamma-metric projection only "
                                  "then)", "a non-diagonal Gamma")
        if self.adaptation.projection == "physical":
            if getattr(self.model, "base", None) is not None and \
                    getattr(self.model, "full_model", None) is not None:
                raise ValidationError(
                    "model", "the full model with the physical projection: a base-parameter "
                    "estimate does not determine the bodies' pseudo-inertias; adapt the full "
                    "model (its estimate is the shadow pi_hat whose E pi_hat is the base "
                    "estimate, docs/robustness.md)", self.model)
            self.adaptation.physical_arrays(p)  # refuses a model without 10 per body
            AD.check_physical_gamma(self.Gamma, p // 10)
        object.__setattr__(self, "soft_start", SoftStart(self.soft_start).duration)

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

    @property
    def Gamma_is_diagonal(self) -> bool:
        G = self.Gamma
        return bool(np.count_nonzero(G - np.diag(np.diag(G))) == 0)

    def initial_state(self, rho0=None) -> np.ndarray:
        """rho_hat(0), shape (p,); zeros by default (the paper's Table 1). With the box
        projection, rho0 is projected onto the box (clipped); with the physical projection,
        every body's parameters are projected onto ``J_i >= eps I``."""
        p = self.model.n_params
        x = np.zeros(p) if rho0 is None else V.array("rho0", rho0, (p,)).copy()
        if self.adaptation.projection == "box":
            x = np.clip(x, self.adaptation.lower, self.adaptation.upper)
        elif self.adaptation.projection == "physical":
            for i in range(p // 10):
                x[10 * i:10 * i + 10] = AD.project_pseudo_inertia(x[10 * i:10 * i + 10],
                                                                  self.adaptation.eps)
        return x

    def consts(self) -> MRACConsts:
        p = self.model.n_params
        return MRACConsts(
            float(self.gamma), np.ascontiguousarray(self.Gamma),
            np.ascontiguousarray(np.linalg.inv(self.Gamma)), self.Gamma_is_diagonal,
            bool(self.include_lambda_dot), bool(self.adapt), bool(self.force_compensation),
            self.gain_rho is None,
            np.zeros(p) if self.gain_rho is None else np.ascontiguousarray(self.gain_rho),
            float(self.mass_floor), *self._robust(p))

    def _robust(self, p):
        a = self.adaptation
        kind, lo, hi, center = a.arrays(p)
        nbody, jmap, jinv, peps = a.physical_arrays(p)
        robust = bool(kind != 0 or a.sigma > 0.0 or a.e_mod > 0.0 or a.dead_zone > 0.0)
        return (int(kind), lo, hi, float(a.sigma), float(a.e_mod), float(a.dead_zone), center,
                float(a.step), float(self.soft_start), int(nbody), jmap, jinv, float(peps),
                robust, bool(self.soft_start > 0.0))

    def new_work(self) -> MRACWork:
        n, p = self.model.n_dof, self.model.n_params
        z = np.zeros
        return MRACWork(z((6, n, n)), z((7, n)), z((4, p)), z((n, p)), z((n, 2 * n)),
                        z((7, 4, 4)))

    def gain_matrices(self, q, dq, rho_hat):
        """``(M_g, C_g)`` used in the gains (27) at this state (the floor applied for
        estimate-based gains)."""
        rho = rho_hat if self.gain_rho is None else self.gain_rho
        Mg = np.ascontiguousarray(self.model.mass_matrix(q, rho))
        Cg = np.ascontiguousarray(self.model.coriolis(q, dq, rho))
        if self.gain_rho is None:
            laws.shift_to_floor(Mg, self.mass_floor, np.empty_like(Mg))
        return Mg, Cg

    def lyapunov(self, q, dq, ref, state, M_plant, rho_true) -> float:
        """Theorem 1's V at this instant (needs the plant's M and true rho)."""
        return self(0.0, q, dq, ref, state, M_plant=M_plant, rho_plant=rho_true).V
