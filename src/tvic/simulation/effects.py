r"""Plant effects that no controller model holds: joint friction and an unmeasured
disturbance torque.

The plant of the engine becomes

.. math::

    M(q)\ddot q + C(q, \dot q)\dot q + N(q) = \tau_a + \tau_e(t) + \tau_f(\dot q) + d(t),
    \qquad
    \tau_{f,i} = -f_{v,i}\,\dot q_i - f_{c,i}\tanh(\dot q_i / v_c),

with viscous coefficients :math:`f_v` [Nm s/rad], Coulomb levels :math:`f_c` [Nm], the
Coulomb smoothing velocity :math:`v_c` [rad/s] (tanh keeps the right-hand side smooth for
RK4; :math:`|\tau_f - \tau_f^{\text{sign}}| \le f_c` only for :math:`|\dot q| \lesssim 2 v_c`),
and :math:`d(t)` any :class:`tvic.profiles.Profile` (for instance a
:class:`~tvic.profiles.Sinusoid` above the loop bandwidth). Unlike the load
:math:`\tau_e`, :math:`d` is never measured: law (36) does not see it. A payload change is
the plant's parameter schedule (``simulate(plant_params=...)``, the scenario's
``[robot.payload]``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ..profiles import Constant, Profile, as_profile

__all__ = ["PlantEffects"]


def _per_joint(name, value, n):
    a = np.atleast_1d(V.array(name, value))
    if a.size not in (1, n) or a.ndim != 1 or np.any(a < 0):
        raise ValidationError(name, f"a number >= 0 or {n} numbers >= 0", value)
    return np.array(np.broadcast_to(a, (n,)), dtype=float)  # writable (see chain._per_joint)


@dataclass(frozen=True)
class PlantEffects:
    """Friction and disturbance of the true plant (see the module).

    Parameters
    ----------
    coulomb : float or array, shape (n,)
        Coulomb friction levels f_c >= 0 [Nm].
    viscous : float or array, shape (n,)
        Viscous friction coefficients f_v >= 0 [Nm s/rad].
    coulomb_velocity : float
        Smoothing velocity v_c > 0 of the Coulomb term [rad/s].
    disturbance : Profile, shape (n,), optional
        Unmeasured disturbance torque d(t) [Nm].
    """

    coulomb: object = 0.0
    viscous: object = 0.0
    coulomb_velocity: float = 1e-2
    disturbance: Profile | None = None

    def __post_init__(self):
        object.__setattr__(self, "coulomb_velocity",
                           V.scalar("effects.coulomb_velocity", self.coulomb_velocity,
                                    positive=True))
        if self.disturbance is not None and not isinstance(self.disturbance, Profile):
            raise ValidationError("effects.disturbance", "a tvic.profiles.Profile",
                                  self.disturbance)

    def arrays(self, n: int):
        """``(fc, fv, vc, has_friction, disturbance signal arrays, has_disturbance)`` for the
        plant record."""
        fc = _per_joint("effects.coulomb", self.coulomb, n)
        fv = _per_joint("effects.viscous", self.viscous, n)
        if self.disturbance is None:
            sig, has = Constant(np.zeros(n)).signal, False
        else:
            sig, has = as_profile("effects.disturbance", self.disturbance, (n,)).signal, True
        has_fric = bool(np.any(fc != 0.0) or np.any(fv != 0.0))
        return fc, fv, float(self.coulomb_velocity), has_fric, sig.arrays(), has

    @property
    def breakpoints(self) -> np.ndarray:
        return self.disturbance.breakpoints if self.disturbance is not None else np.zeros(0)

    def describe(self) -> dict:
        return {"coulomb": np.atleast_1d(self.coulomb).tolist(),
                "viscous": np.atleast_1d(self.viscous).tolist(),
                "coulomb_velocity": self.coulomb_velocity,
                "disturbance": self.disturbance is not None}
