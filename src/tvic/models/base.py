r"""The manipulator-model interface.

A model is constant data (a frozen object) plus algorithms on it; it never holds the
simulation state. Every model is linear in its parameter vector :math:`\rho`:

.. math::

    M(q)\,a + C(q, \dot q)\,w + N(q) = Y(q, \dot q, w, a)\,\rho ,

with :math:`C` Christoffel-consistent, so :math:`\dot M = C + C^T` (paper eqs. (8), (9),
(17)). Because of that linearity the dynamics can be evaluated at any parameter vector
(``rho=``): the true plant, a user's nominal guess, or the controller's estimate.

Every model gives the one compiled engine its dynamics through :meth:`ManipulatorModel.compiled`
(the analytic 2R's closed forms, the compiled kinematic tree of a URDF); the Python methods
below serve users, tests and references.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from .. import _validate as V



class ModelFns(NamedTuple):
    """A model's compiled dynamics, each a first-class compiled function in a one-element
    tuple (numba then types it as a function type, which keeps the disk cache valid; see
    :func:`tvic._nb.compile_model_functions`). ``data`` is the model's constant record and
    ``work`` its scratch record (:class:`CompiledModel`); outputs are written in place:

    - ``mass[0](data, work, q, rho, M)``: M(q; rho), shape (n, n) [kg m^2];
    - ``coriolis[0](data, work, q, dq, rho, C)``: Christoffel-consistent C(q, dq; rho);
    - ``gravity[0](data, work, q, rho, N)``: N(q; rho), shape (n,) [Nm];
    - ``bias[0](data, work, q, dq, rho, h)``: h = C(q, dq; rho) dq + N(q; rho) [Nm];
    - ``regressor[0](data, work, q, dq, w, a, Y)``: Y(q, dq, w, a), shape (n, p), with
      ``Y rho = M a + C(q, dq) w + N``.

    All arrays float64 and C-contiguous; none of the functions allocates.
    """

    mass: tuple
    coriolis: tuple
    gravity: tuple
    bias: tuple
    regressor: tuple


class CompiledModel(NamedTuple):
    """What a model gives the compiled engine (:meth:`ManipulatorModel.compiled`).

    The model/data split of Pinocchio: ``fns`` and ``data`` are constant and shared freely
    (threads included); ``make_work()`` returns a new scratch record, one per run and
    thread, that the functions overwrite.
    """

    fns: ModelFns        #: the compiled functions
    data: object         #: constant record of the model (a namedtuple of arrays), read only
    make_work: object    #: ``make_work()`` -> a new scratch record



class ManipulatorModel(ABC):
    """Rigid serial manipulator :math:`M(q)\\ddot q + C(q,\\dot q)\\dot q + N(q) - \\tau_e = \\tau_a`.

    Subclasses implement the ``_``-prefixed methods on validated float64 arrays; the public
    methods validate once at the boundary.
    """

    #: human-readable name
    name: str = "model"

    @property
    @abstractmethod
    def n_dof(self) -> int:
        """Number of joints."""

    @property
    @abstractmethod
    def n_params(self) -> int:
        """Length of the parameter vector rho."""

    @abstractmethod
    def parameters(self) -> np.ndarray:
        """The model's own parameter vector rho, shape (n_params,)."""

    @property
    def parameter_names(self) -> list[str]:
        return [f"rho{i + 1}" for i in range(self.n_params)]


    def compiled(self) -> CompiledModel | None:
        """The compiled dynamics (:class:`CompiledModel`) that the compiled engine runs, or
        None for a model without them. Constant: build it once and cache it."""
        return None

    @property
    def joint_names(self) -> list[str]:
        return [f"q{i + 1}" for i in range(self.n_dof)]

    # --- algorithms on validated arrays -------------------------------------------------
    @abstractmethod
    def _mass(self, q, rho) -> np.ndarray: ...

    @abstractmethod
    def _coriolis(self, q, dq, rho) -> np.ndarray: ...

    @abstractmethod
    def _gravity(self, q, rho) -> np.ndarray: ...

    @abstractmethod
    def _regressor(self, q, dq, w, a) -> np.ndarray: ...

    # --- public, validated --------------------------------------------------------------
    def _rho(self, rho):
        if rho is None:
            return self.parameters()
        return V.array("rho", rho, (self.n_params,))

    def _q(self, name, x):
        return V.array(name, x, (self.n_dof,))

    def mass_matrix(self, q, rho=None) -> np.ndarray:
        """Inertia matrix M(q; rho), shape (n_dof, n_dof) [kg m^2], symmetric positive definite
        for physical parameters."""
        return self._mass(self._q("q", q), self._rho(rho))

    def coriolis(self, q, dq, rho=None) -> np.ndarray:
        """Christoffel-consistent Coriolis matrix C(q, dq; rho), shape (n_dof, n_dof)
        [kg m^2 / s]; ``M' = C + C^T``."""
        return self._coriolis(self._q("q", q), self._q("dq", dq), self._rho(rho))

    def gravity(self, q, rho=None) -> np.ndarray:
        """Gravity (and elastic) torque N(q; rho), shape (n_dof,) [Nm]."""
        return self._gravity(self._q("q", q), self._rho(rho))

    def regressor(self, q, dq, dqr, ddqr) -> np.ndarray:
        """Slotine-Li regressor Y(q, dq, dqr, ddqr), shape (n_dof, n_params), with
        ``Y rho = M ddqr + C(q, dq) dqr + N``."""
        return self._regressor(self._q("q", q), self._q("dq", dq), self._q("dqr", dqr),
                               self._q("ddqr", ddqr))

    def forward_dynamics(self, q, dq, tau, rho=None) -> np.ndarray:
        """Joint acceleration ``M^{-1} (tau - C dq - N)``, shape (n_dof,) [rad/s^2]."""
        q, dq, tau = self._q("q", q), self._q("dq", dq), self._q("tau", tau)
        return self._forward_dynamics(q, dq, tau, self._rho(rho))

    def _forward_dynamics(self, q, dq, tau, rho) -> np.ndarray:
        """``M^{-1}(tau - C dq - N)`` on validated arrays (models may override, e.g. ABA)."""
        return np.linalg.solve(self._mass(q, rho),
                               tau - self._coriolis(q, dq, rho) @ dq - self._gravity(q, rho))


    def kinetic_energy(self, q, dq, rho=None) -> float:
        q, dq = self._q("q", q), self._q("dq", dq)
        return 0.5 * float(dq @ self._mass(q, self._rho(rho)) @ dq)
