r"""MuJoCo as the plant (optional extra ``pip install tvic[mujoco]``).

The controller stays tvic's compiled step (:class:`tvic.simulation.ControlStepper`, the
same ``tick`` as the engine's sampled control); MuJoCo integrates the arm, its contacts and
pushes:

- :func:`planar2r_mjcf`: the paper's 2R (Table 1) as MJCF, joint damping, armature,
  friction loss and gravity in the plane all zero, so that MuJoCo's ``M`` and ``C dq``
  equal the analytic model's (checked to 1e-12 in the tests).
- :class:`MujocoPlant`: the constant part (the MJCF text, the compiled ``MjModel``, its
  integrator and timestep); :meth:`MujocoPlant.panda` compiles the Panda's URDF.
- :func:`simulate_mujoco`: the closed loop, zero-order hold at the control period, the
  external torque held over each step at its value at mid-step, contact forces measured from
  MuJoCo; returns a :class:`tvic.simulation.SimulationResult` with the contact signals.
- :class:`Wall`, :class:`Push`: contact scenarios (a compliant wall, present from the start
  or appearing at ``t_on``; a force pushing on a link).
- :mod:`tvic.mujoco.contact`: what the target impedance (31) predicts at the contact.

Nothing here imports ``mujoco`` until it is used; without it a
:class:`tvic.errors.MissingDependencyError` names the extra.
"""
from __future__ import annotations

from ._import import require_mujoco
from .mjcf import Push, Wall, planar2r_mjcf
from .plant import INTEGRATORS, MujocoPlant, simulate_mujoco

__all__ = ["require_mujoco", "planar2r_mjcf", "Wall", "Push", "MujocoPlant", "simulate_mujoco",
           "INTEGRATORS"]
