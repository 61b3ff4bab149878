r"""The paper's comparison controller ("He et al. 2020"), as SPEC section 4 reads it.

The paper gives no details. The default reading is law (4) with :math:`H = \hat M`, the
damping (32) :math:`D(t) = \gamma I + K(t) M/\gamma` on the true :math:`M`, and the same
zero initial parameters as the MRAC controller without adaptation. With
:math:`\hat M = \hat C = \hat N = 0` law (4) reduces to the time-varying PD law

.. math::

    \tau_a = -D(t, q)\,\dot e - K(t)\,e ,

which is what this type computes (an assumption, documented as such in the reproduction).
It is also the worked example of adding a controller type to tvic: one module with

1. a frozen dataclass subclassing :class:`~tvic.controllers.base.Controller`, decorated
   with :func:`~tvic.controllers.base.register`;
2. its constants as a named tuple (:meth:`Comparison.consts`) and its scratch
   (:meth:`Comparison.new_work`);
3. a ``_step`` and a ``_diag`` function in numba's subset of Python, with the signatures of
   :mod:`tvic.controllers.base`, calling the model through ``mf`` and the laws through
   :mod:`tvic.controllers.laws`.

The engine, the Python call, the scenario files and the result files then take it as they
take every other type.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from .. import _dispatch as D
from . import laws
from .base import NONFINITE_INPUT, NONFINITE_OUTPUT, OK, Controller, register, write_diag

__all__ = ["Comparison", "comparison_controller"]


class ComparisonConsts(NamedTuple):
    gamma: float             #: gamma of (32)
    damping_rho: np.ndarray  #: parameters of M in (32), (p,)
    alpha: float             #: alpha of Remark 1's V (H = M(q; damping_rho))


class ComparisonWork(NamedTuple):
    Md: np.ndarray
    D: np.ndarray
    e: np.ndarray
    de: np.ndarray


def _step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx):
    n = q.shape[0]
    D.mass(md, mw, q, c.damping_rho, w.Md)
    for i in range(n):
        for j in range(n):
            if not np.isfinite(w.Md[i, j]):
                return NONFINITE_INPUT
    laws.theorem2_damping(c.gamma, ref.K, w.Md, w.D)
    for i in range(n):
        w.e[i] = q[i] - ref.qd[i]
        w.de[i] = dq[i] - ref.dqd[i]
    laws.impedance_pd(w.e, w.de, ref.K, w.D, tau)
    for i in range(n):
        for j in range(n):
            A[i, j] = 0.0
        if not np.isfinite(tau[i]):
            return NONFINITE_OUTPUT
    return OK


def _diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out):
    write_diag(out, w.e, False, laws.remark1_lyapunov(c.alpha, w.e, w.de, w.Md, ref.K, w.D),
               np.nan, w.D)


@register("comparison")
@dataclass(frozen=True, eq=False)
class Comparison(Controller):
    r"""Time-varying PD law :math:`\tau_a = -D(t, q)\dot e - K(t)e` with the damping (32),
    :math:`D = \gamma I + K(t)M(q; \rho_D)/\gamma`: law (4) with a zero model and
    :math:`H = \hat M` (the SPEC reading of the paper's comparison controller).

    Parameters
    ----------
    model : ManipulatorModel
        Model structure (its M, at ``damping_rho``, enters (32)).
    gamma : float
        gamma of (32), > 0 (the paper's 0.04).
    damping_rho : array, shape (p,), optional
        Parameters of M in (32); default the model's own (true) parameters.
    alpha : float
        alpha of the logged Remark 1 Lyapunov function (with ``H = M(q; damping_rho)``).
    """

    model: ManipulatorModel
    gamma: float = 0.04
    damping_rho: np.ndarray | None = None
    alpha: float = 1.0
    name: str = "comparison"

    _step = _step
    _diag = _diag

    def __post_init__(self):
        if not isinstance(self.model, ManipulatorModel):
            raise ValidationError("model", "a ManipulatorModel", self.model)
        object.__setattr__(self, "gamma", V.scalar("gamma", self.gamma, positive=True))
        dr = self.model.parameters() if self.damping_rho is None else self.damping_rho
        object.__setattr__(self, "damping_rho",
                           V.array("damping_rho", dr, (self.model.n_params,)))
        object.__setattr__(self, "alpha", V.scalar("alpha", self.alpha, positive=True))

    def consts(self) -> ComparisonConsts:
        return ComparisonConsts(float(self.gamma), np.ascontiguousarray(self.damping_rho),
                                float(self.alpha))

    def new_work(self) -> ComparisonWork:
        n = self.model.n_dof
        return ComparisonWork(np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros(n))


def comparison_controller(model: ManipulatorModel, gamma: float = 0.04, damping_rho=None,
                          model_rho=None, alpha: float = 1.0):
    """The paper's comparison controller: :class:`Comparison` (the SPEC reading, a zero
    model in law (4)), or, when ``model_rho`` is given and not zero, law (4) itself with
    that model, ``H = M^`` and the damping (32)
    (:class:`~tvic.controllers.model_based.ModelBased`), named "comparison"."""
    if model_rho is None or not np.any(np.asarray(model_rho, dtype=float)):
        return Comparison(model, gamma, damping_rho, alpha)
    from .model_based import ModelBased

    dr = model.parameters() if damping_rho is None else damping_rho
    return ModelBased(model, model_rho, H=None, damping_gamma=gamma, damping_rho=dr,
                      alpha=alpha, name="comparison")
