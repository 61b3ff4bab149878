r"""MJCF text for the paper's 2R, and the contact elements (walls, pushes).

The 2R (:func:`planar2r_mjcf`) is two hinge bodies about the world z axis, link ``i`` of
mass ``m_i`` with its centre of mass at ``(Lc_i, 0, 0)`` in its joint frame and inertia
``I_i`` about the axis through it; the second joint sits at ``(L1, 0, 0)``. With no gravity
in the plane, no joint damping, armature or friction loss, MuJoCo's joint-space inertia is
exactly (37)'s ``M(q)`` and its bias force exactly ``C(q, dq) dq``. The links' capsules are
drawing only (no mass: ``inertiafromgeom="false"``, no collisions); the tip carries a small
sphere that collides with the walls.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from ..errors import ValidationError

__all__ = ["Wall", "Push", "planar2r_mjcf", "DEFAULT_SOLREF", "DEFAULT_SOLIMP"]

#: MuJoCo's defaults (time constant [s], damping ratio) and (d0, d_width, width [m],
#: midpoint, power): the wall's contact softness unless a wall states its own.
DEFAULT_SOLREF = (0.02, 1.0)
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


def _vec3(name, v):
    a = V.array(name, v)
    if a.shape == (2,):
        a = np.array([a[0], a[1], 0.0])
    if a.shape != (3,):
        raise ValidationError(name, "2 or 3 numbers [m] (planar: z = 0)", v)
    return a


@dataclass(frozen=True)
class Wall:
    r"""A compliant wall: a box whose face through ``point`` has the outward ``normal``
    (pointing to the free side, towards the arm).

    Parameters
    ----------
    point : array, shape (2,) or (3,)
        A point of the contact face [m] (world frame; planar: z = 0).
    normal : array, shape (2,) or (3,)
        Outward normal of the face (normalised here).
    t_on : float
        The wall is present on ``t > t_on`` [s] (0: from the start); before, it is far away
        (a mocap body moved into place at the first step after ``t_on``).
    solref : (float, float)
        MuJoCo's contact reference: ``(timeconst [s], dampratio)``, or with both negative
        ``(-stiffness [N/m], -damping [N s/m])``.
    solimp : 5 floats
        MuJoCo's impedance ``(d0, d_width, width [m], midpoint, power)``.
    half_size : float
        Half the face's side [m].
    thickness : float
        Half the box's thickness [m].
    friction : float
        Sliding friction coefficient; 0 (default) makes the contact frictionless (condim 1:
        the force is along the normal only).
    name : str
    """

    point: object
    normal: object
    t_on: float = 0.0
    solref: tuple = DEFAULT_SOLREF
    solimp: tuple = DEFAULT_SOLIMP
    half_size: float = 2.0
    thickness: float = 0.05
    friction: float = 0.0
    name: str = "wall"

    def __post_init__(self):
        p = _vec3("wall.point", self.point)
        nv = _vec3("wall.normal", self.normal)
        nn = float(np.linalg.norm(nv))
        if not nn > 0:
            raise ValidationError("wall.normal", "a non-zero vector", self.normal)
        object.__setattr__(self, "point", p)
        object.__setattr__(self, "normal", nv / nn)
        object.__setattr__(self, "t_on", V.scalar("wall.t_on", self.t_on, nonneg=True))
        sr = V.array("wall.solref", self.solref, (2,))
        if not ((sr[0] > 0 and sr[1] > 0) or (sr[0] < 0 and sr[1] <= 0)):
            raise ValidationError("wall.solref", "(timeconst > 0, dampratio > 0) or "
                                  "(-stiffness < 0, -damping <= 0)", self.solref)
        si = V.array("wall.solimp", self.solimp, (5,))
        if not (0 < si[0] < 1 and 0 < si[1] < 1 and si[2] > 0 and 0 < si[3] < 1 and si[4] >= 1):
            raise ValidationError("wall.solimp", "0 < d0, d_width < 1, width > 0, 0 < midpoint "
                                  "< 1, power >= 1", self.solimp)
        object.__setattr__(self, "solref", tuple(float(x) for x in sr))
        object.__setattr__(self, "solimp", tuple(float(x) for x in si))
        for f in ("half_size", "thickness"):
            object.__setattr__(self, f, V.scalar(f"wall.{f}", getattr(self, f), positive=True))
        object.__setattr__(self, "friction", V.scalar("wall.friction", self.friction,
                                                      nonneg=True))

    @property
    def center(self) -> np.ndarray:
        """Centre of the box [m]: ``point - thickness * normal``."""
        return self.point - self.thickness * self.normal

    def penetration(self, x) -> np.ndarray:
        """Depth of points ``x`` (shape (..., 3)) behind the face [m] (negative: in front)."""
        return -(np.asarray(x, dtype=float) - self.point) @ self.normal

    def xml(self, i: int) -> str:
        c = self.center
        far = c + np.array([0.0, 0.0, 100.0])
        pos = c if self.t_on == 0 else far
        condim = 1 if self.friction == 0 else 3
        fr = f"{self.friction:.17g} 0.005 0.0001" if self.friction else "1 0.005 0.0001"
        return (f'<body name="wall{i}" mocap="true" pos="{_f(pos)}">'
                f'<geom name="wall{i}" type="box" size="{self.half_size:.17g} '
                f'{self.half_size:.17g} {self.thickness:.17g}" zaxis="{_f(self.normal)}" '
                f'contype="1" conaffinity="1" condim="{condim}" friction="{fr}" '
                f'solref="{_f(self.solref)}" solimp="{_f(self.solimp)}" '
                f'rgba="0.8 0.5 0.3 0.6"/></body>')


@dataclass(frozen=True)
class Push:
    """A force pushing on a link (a hand on the arm): ``force`` (world frame [N]) at
    ``point`` (the body's frame [m]) on ``(t_on, t_off]``, held over each step at its
    mid-step value, applied through ``mj_applyFT`` (the joint torque it causes is
    ``J_point^T force``).

    Parameters
    ----------
    body : str
        MuJoCo body name (the 2R: ``"link1"``, ``"link2"``).
    force : array, shape (2,) or (3,)
    point : array, shape (2,) or (3,)
    t_on, t_off : float
        [s], ``t_off > t_on``.
    """

    body: str
    force: object
    point: object = (0.0, 0.0, 0.0)
    t_on: float = 0.0
    t_off: float = 1.0

    def __post_init__(self):
        if not isinstance(self.body, str) or not self.body:
            raise ValidationError("push.body", "a MuJoCo body name", self.body)
        object.__setattr__(self, "force", _vec3("push.force", self.force))
        object.__setattr__(self, "point", _vec3("push.point", self.point))
        t_on = V.scalar("push.t_on", self.t_on, nonneg=True)
        t_off = V.scalar("push.t_off", self.t_off, nonneg=True)
        if not t_off > t_on:
            raise ValidationError("push.t_off", f"a time after t_on = {t_on} s", self.t_off)
        object.__setattr__(self, "t_on", t_on)
        object.__setattr__(self, "t_off", t_off)

    def active(self, t: float) -> bool:
        return self.t_on < t <= self.t_off


def _f(a) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.atleast_1d(a))


def planar2r_mjcf(model=None, *, timestep: float = 1e-3, integrator: str = "RK4",
                  walls=(), tip_radius: float = 0.02) -> str:
    """MJCF of the planar 2R.

    Parameters
    ----------
    model : tvic.models.Planar2R, optional
        Link parameters (default Table 1); its in-plane gravity must be 0.
    timestep : float
        MuJoCo's step [s].
    integrator : str
        MuJoCo's integrator name ("RK4", "Euler", "implicit", "implicitfast").
    walls : sequence of Wall
        Walls; without any, contact is disabled.
    tip_radius : float
        Radius of the tip sphere that touches the walls [m].
    """
    from ..models import Planar2R

    m = Planar2R.paper() if model is None else model
    if not isinstance(m, Planar2R):
        raise ValidationError("model", "a tvic.models.Planar2R", m)
    if m.g != 0:
        raise ValidationError("model.g", "0 (the MJCF 2R is the paper's horizontal arm)", m.g)
    timestep = V.scalar("timestep", timestep, positive=True)
    r = V.scalar("tip_radius", tip_radius, positive=True)
    for w in walls:
        if not isinstance(w, Wall):
            raise ValidationError("walls", "tvic.mujoco.Wall items", w)
    flag = "" if walls else '<flag contact="disable"/>'
    wall_xml = "".join(w.xml(i) for i, w in enumerate(walls))
    return f"""<mujoco model="planar2r">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep:.17g}" integrator="{integrator}" gravity="0 0 0">{flag}</option>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default><joint damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0.2 0 2.6" xyaxes="1 0 0 0 1 0"/>
    <geom name="floor" type="plane" size="2 2 0.01" pos="0 0 -0.06" rgba="0.92 0.92 0.92 1"/>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1"/>
      <inertial pos="{m.Lc1:.17g} 0 0" mass="{m.m1:.17g}" diaginertia="{m.I1:.17g} {m.I1:.17g} {m.I1:.17g}"/>
      <geom type="capsule" fromto="0 0 0 {m.L1:.17g} 0 0" size="0.03" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="{m.L1:.17g} 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1"/>
        <inertial pos="{m.Lc2:.17g} 0 0" mass="{m.m2:.17g}" diaginertia="{m.I2:.17g} {m.I2:.17g} {m.I2:.17g}"/>
        <geom type="capsule" fromto="0 0 0 {m.L2:.17g} 0 0" size="0.025" rgba="0.3 0.6 0.9 1"/>
        <site name="tip" pos="{m.L2:.17g} 0 0"/>
        <geom name="tip" type="sphere" pos="{m.L2:.17g} 0 0" size="{r:.17g}" contype="1"
              conaffinity="1" condim="1" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
    {wall_xml}
  </worldbody>
</mujoco>
"""
