r"""The model-based time-varying impedance law (4) (Kronander and Billard; Lemma 1).

.. math::

    \tau_a = \hat M \ddot q_d + \hat C \dot q_d + \hat N + (\hat M - H)\ddot e
             + (\hat C - D(t))\dot e - K(t) e ,

which with an exact model and ideal acceleration feedback yields the target (2),
:math:`H\ddot e + D(t)\dot e + K(t) e = \tau_e`, stable under the state-independent
conditions (3) (:mod:`tvic.certificates`). The acceleration term is returned as the gain
``A = M^ - H`` of ``tau_applied = tau0 + A q''``: the engine solves the algebraic loop
exactly under continuous control and uses the last measured acceleration under sampled
control. With ``H = M^`` (Remark 5) ``A = 0``: no acceleration feedback is needed.

The arithmetic is :func:`tvic.controllers.laws.model_based_law`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from .. import _dispatch as D
from .._static import static
from . import laws
from .base import NONFINITE_INPUT, NONFINITE_OUTPUT, OK, Controller, register, write_diag

__all__ = ["ModelBased", "ModelBasedConsts"]


class ModelBasedConsts(NamedTuple):
    """The constants of a :class:`ModelBased` controller, as the compiled step reads them."""

    model_rho: np.ndarray    #: parameters of M^, C^, N^, (p,)
    H: np.ndarray            #: constant target inertia (n, n) (unused when h_model)
    h_model: bool            #: H = M^(q) (Remark 5)
    d_thm2: bool             #: D(t) from (32) instead of the task's profile
    dgamma: float            #: gamma of (32)
    damping_rho: np.ndarray  #: parameters of M in (32), (p,)
    alpha: float             #: alpha of Remark 1's V

    #: fields that select code paths (:mod:`tvic._static`)
    STATIC = ("h_model", "d_thm2")


class ModelBasedWork(NamedTuple):
    Mh: np.ndarray
    Ch: np.ndarray
    Nh: np.ndarray
    Md: np.ndarray
    D: np.ndarray
    e: np.ndarray
    de: np.ndarray


def _step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx):
    """Compiled step of law (4)."""
    n = q.shape[0]
    for i in range(n):
        w.e[i] = q[i] - ref.qd[i]
        w.de[i] = dq[i] - ref.dqd[i]
    D.mass(md, mw, q, c.model_rho, w.Mh)
    D.coriolis(md, mw, q, dq, c.model_rho, w.Ch)
    D.gravity(md, mw, q, c.model_rho, w.Nh)
    if static(c.d_thm2):
        D.mass(md, mw, q, c.damping_rho, w.Md)
        laws.theorem2_damping(c.dgamma, ref.K, w.Md, w.D)
    else:
        for i in range(n):
            for j in range(n):
                w.D[i, j] = ref.D[i, j]
    for i in range(n):
        if not np.isfinite(w.Nh[i]):
            return NONFINITE_INPUT
        for j in range(n):
            if not (np.isfinite(w.Mh[i, j]) and np.isfinite(w.Ch[i, j])):
                return NONFINITE_INPUT
    if static(c.h_model):
        laws.model_based_law(w.e, w.de, ref.dqd, ref.ddqd, ref.K, w.D, w.Mh, w.Mh, w.Ch, w.Nh,
                             tau, A)
    else:
        laws.model_based_law(w.e, w.de, ref.dqd, ref.ddqd, ref.K, w.D, c.H, w.Mh, w.Ch, w.Nh,
                             tau, A)
    for i in range(n):
        if not np.isfinite(tau[i]):
            return NONFINITE_OUTPUT
    return OK


def _diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out):
    """Remark 1's V with this controller's H and alpha, and D; s and K_D do not apply."""
    if static(c.h_model):
        V = laws.remark1_lyapunov(c.alpha, w.e, w.de, w.Mh, ref.K, w.D)
    else:
        V = laws.remark1_lyapunov(c.alpha, w.e, w.de, c.H, ref.K, w.D)
    write_diag(out, w.e, False, V, np.nan, w.D)


@register("model_based")
@dataclass(frozen=True, eq=False)
class ModelBased(Controller):
    r"""Model-based time-varying impedance law (4) (Kronander-Billard, Lemma 1).

    :math:`\tau_a = \hat M\ddot q_d + \hat C\dot q_d + \hat N + (\hat M - H)\ddot e
    + (\hat C - D(t))\dot e - K(t)e`; with an exact model the closed loop is (2),
    :math:`H\ddot e + D(t)\dot e + K(t)e = \tau_e`. See :mod:`tvic.controllers.model_based`.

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

    _step = _step
    _diag = _diag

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
    def acc_feedback(self) -> bool:
        return self.H is not None

    @property
    def needs_task_damping(self) -> bool:
        return self.damping_gamma is None

    def consts(self) -> ModelBasedConsts:
        n, p = self.model.n_dof, self.model.n_params
        return ModelBasedConsts(
            np.ascontiguousarray(self.model_rho),
            np.zeros((n, n)) if self.H is None else np.ascontiguousarray(self.H),
            self.H is None, self.damping_gamma is not None, float(self.damping_gamma or 0.0),
            np.zeros(p) if self.damping_rho is None else np.ascontiguousarray(self.damping_rho),
            float(self.alpha))

    def new_work(self) -> ModelBasedWork:
        n = self.model.n_dof
        z = np.zeros
        return ModelBasedWork(z((n, n)), z((n, n)), z(n), z((n, n)), z((n, n)), z(n), z(n))
