r"""The planar 2R arm of the paper (section 4, eq. (37), Table 1), with optional gravity.

Horizontal plane (the paper's case, ``g = 0``), three parameters:

.. math::

    m_{11} = \rho_1 + 2 \rho_3 \cos q_2,\quad m_{12} = m_{21} = \rho_2 + \rho_3 \cos q_2,\quad
    m_{22} = \rho_2,

    c_{11} = -\rho_3 \sin q_2\, \dot q_2,\quad c_{12} = -\rho_3 \sin q_2 (\dot q_1 + \dot q_2),\quad
    c_{21} = \rho_3 \sin q_2\, \dot q_1,\quad c_{22} = 0,

    \rho_1 = I_1 + m_1 L_{c1}^2 + I_2 + m_2 (L_1^2 + L_{c2}^2),\quad
    \rho_2 = I_2 + m_2 L_{c2}^2,\quad \rho_3 = m_2 L_1 L_{c2}.

(``I_i`` are the link inertias about their centres of mass.) With ``g > 0`` the
arm moves in a vertical plane, angles measured from the horizontal, and two parameters
join: :math:`\rho_4 = (m_1 L_{c1} + m_2 L_1) g`, :math:`\rho_5 = m_2 L_{c2} g`, with
:math:`N = (\rho_4 \cos q_1 + \rho_5 \cos(q_1 + q_2),\ \rho_5 \cos(q_1 + q_2))`.

The Slotine-Li regressor is the paper's eq. (38) (plus the gravity columns).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _validate as V
from .base import CompiledModel, ManipulatorModel


_COMPILED = None


class Planar2RData(NamedTuple):
    """The 2R family's constant record (its dynamics are all in rho)."""

    n_dof: int


def _trig_cache() -> np.ndarray:
    """The 2R's work record: the cached trigonometry of the last q (NaN: none yet)."""
    return np.full(7, np.nan)


def planar2r_compiled():
    """The 2R's :class:`~tvic.models.base.CompiledModel` (compiled or loaded on first use):
    no constant data, and a work record that caches the trigonometry of the last q."""
    global _COMPILED
    if _COMPILED is None:
        from .._nb import compile_model_functions
        from . import _planar2r_kernels as k

        data = Planar2RData(2)
        fns = compile_model_functions(k.cm_mass, k.cm_coriolis, k.cm_gravity, k.cm_bias,
                                      k.cm_regressor, data, _trig_cache(), inline=True)
        _COMPILED = CompiledModel(fns, data, _trig_cache)
    return _COMPILED


@dataclass(frozen=True)
class Planar2R(ManipulatorModel):
    """Planar two-link arm with revolute joints.

    Parameters
    ----------
    m1, m2 : float
        Link masses [kg].
    L1, L2 : float
        Link lengths [m] (``L2`` does not enter the dynamics; kept for kinematics/plots).
    Lc1, Lc2 : float
        Distance from each joint axis to its link's centre of mass [m].
    I1, I2 : float
        Link inertias about the centre of mass, normal to the plane [kg m^2].
    g : float
        Gravitational acceleration in the plane of motion [m/s^2]; 0 (default) is the
        paper's horizontal arm with three parameters, > 0 adds two gravity parameters.
    """

    m1: float = 2.0
    m2: float = 2.0
    L1: float = 0.5
    L2: float = 0.6
    Lc1: float = 0.3
    Lc2: float = 0.4
    I1: float = 0.18
    I2: float = 0.32
    g: float = 0.0
    name: str = "planar2r"

    def __post_init__(self):
        for f in ("m1", "m2", "L1", "L2"):
            V.scalar(f, getattr(self, f), positive=True)
        for f in ("Lc1", "Lc2", "I1", "I2", "g"):
            V.scalar(f, getattr(self, f), nonneg=True)
        for f in ("m1", "m2", "L1", "L2", "Lc1", "Lc2", "I1", "I2", "g"):
            object.__setattr__(self, f, float(getattr(self, f)))

    @classmethod
    def paper(cls) -> "Planar2R":
        """Table 1 of the paper: rho = (1.5, 0.64, 0.4)."""
        return cls()

    @property
    def n_dof(self) -> int:
        return 2

    @property
    def n_params(self) -> int:
        return 5 if self.g > 0 else 3

    @property
    def parameter_names(self) -> list[str]:
        names = ["r1 [kg m^2]", "r2 [kg m^2]", "r3 [kg m^2]"]
        return names + ["r4 [Nm]", "r5 [Nm]"] if self.g > 0 else names

    def parameters(self) -> np.ndarray:
        r1 = self.I1 + self.m1 * self.Lc1**2 + self.I2 + self.m2 * (self.L1**2 + self.Lc2**2)
        r2 = self.I2 + self.m2 * self.Lc2**2
        r3 = self.m2 * self.L1 * self.Lc2
        rho = [r1, r2, r3]
        if self.g > 0:
            rho += [(self.m1 * self.Lc1 + self.m2 * self.L1) * self.g,
                    self.m2 * self.Lc2 * self.g]
        return np.array(rho)

    def compiled(self) -> CompiledModel:
        return planar2r_compiled()

    def _mass(self, q, rho):
        cm, out = self.compiled(), np.empty((2, 2))
        cm.fns.mass[0](cm.data, cm.make_work(), q, rho, out)
        return out

    def _coriolis(self, q, dq, rho):
        cm, out = self.compiled(), np.empty((2, 2))
        cm.fns.coriolis[0](cm.data, cm.make_work(), q, dq, rho, out)
        return out

    def _gravity(self, q, rho):
        cm, out = self.compiled(), np.empty(2)
        cm.fns.gravity[0](cm.data, cm.make_work(), q, rho, out)
        return out

    def _regressor(self, q, dq, w, a):
        cm, out = self.compiled(), np.empty((2, self.n_params))
        cm.fns.regressor[0](cm.data, cm.make_work(), q, dq, w, a, out)
        return out

    def forward_kinematics(self, q) -> np.ndarray:
        """Elbow and tip positions in the plane, shape (2, 2) [m]."""
        q = self._q("q", q)
        p1 = self.L1 * np.array([np.cos(q[0]), np.sin(q[0])])
        p2 = p1 + self.L2 * np.array([np.cos(q[0] + q[1]), np.sin(q[0] + q[1])])
        return np.stack([p1, p2])
