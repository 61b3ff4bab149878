r"""Model mismatch as a user has it: nominal models, unknown payloads, payload changes.

The plant is the true model; the controller's Theorem 2 gains (27) use a *nominal* model,
made here from the true one:

- :func:`perturbed`: masses and rotational inertias scaled, centres of mass shifted, per
  body (:math:`m' = s_m m`, :math:`c' = c + \Delta c`, :math:`I_c' = s_I I_c`, with
  :math:`I_c` the inertia about the centre of mass), physically consistent;
- :func:`with_payload`: a rigid payload (mass, com, optional inertia) fixed in a frame
  of the arm (by default the tool frame), added to the parameters of the body carrying it
  (dynamic parameters of rigidly joined bodies add, once expressed in the same frame);
- :func:`nominal_model`: the two together ("30 % off, payload unknown");
- :func:`payload_schedule`: the plant's parameters as a function of time, a payload picked
  up at ``t_on`` (and released at ``t_off``), for ``simulate(..., plant_params=...)``.

Supported models are registered in :data:`ADAPTERS` (Pinocchio URDF models, their
base-parameter form, the analytic planar 2R).

Per body, the 10 parameters :math:`\pi = (m, m c, I_o)` (Pinocchio order, inertia about the
joint-frame origin) relate to :math:`(m, c, I_c)` by
:math:`I_o = I_c + m\,(\|c\|^2 \mathbb 1 - c c^T)`.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from .base import ManipulatorModel
from .base_params import BaseParameterModel
from .pinocchio_model import PinocchioModel
from .planar2r import Planar2R

__all__ = ["perturbed", "with_payload", "nominal_model", "payload_parameters",
           "payload_schedule", "inertial_to_parameters", "parameters_to_inertial", "ADAPTERS"]

_SYM = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))  # Pinocchio's Ixx Ixy Iyy Ixz Iyz Izz


def inertial_to_parameters(mass: float, com, inertia_com) -> np.ndarray:
    """``(m, c [m], I_c [kg m^2] (3, 3))`` to the 10 dynamic parameters (Pinocchio order)."""
    c = np.asarray(com, dtype=float)
    Ic = np.asarray(inertia_com, dtype=float)
    Io = Ic + mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.concatenate([[mass], mass * c, [Io[i, j] for i, j in _SYM]])


def parameters_to_inertial(pi):
    """The 10 dynamic parameters to ``(m, c, I_c)``; ``m`` must be nonzero."""
    pi = np.asarray(pi, dtype=float)
    m = float(pi[0])
    if m == 0.0:
        raise ValidationError("pi", "a body with nonzero mass", pi)
    c = pi[1:4] / m
    Io = np.empty((3, 3))
    for k, (i, j) in enumerate(_SYM):
        Io[i, j] = Io[j, i] = pi[4 + k]
    Ic = Io - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return m, c, Ic


def _per_body(name, value, nb, width=None):
    """Scalar or per-body value: returns shape (nb,) or (nb, width)."""
    if np.ndim(value) == 0:
        v = V.scalar(name, value)
        return np.full(nb, v) if width is None else np.full((nb, width), v)
    a = V.array(name, value)
    if width is None:
        if a.shape != (nb,):
            raise ValidationError(name, f"a scalar or shape ({nb},)", f"shape {a.shape}")
        return a
    if a.shape == (width,):
        return np.tile(a, (nb, 1))
    if a.shape != (nb, width):
        raise ValidationError(name, f"shape ({width},) or ({nb}, {width})", f"shape {a.shape}")
    return a


# --------------------------------------------------------------------------- adapters
class _PinocchioAdapter:
    @staticmethod
    def perturb(model: PinocchioModel, mass_scale, inertia_scale, com_offset, name):
        nb = model.n_bodies
        sm = _per_body("mass_scale", mass_scale, nb)
        sI = sm if inertia_scale is None else _per_body("inertia_scale", inertia_scale, nb)
        dc = _per_body("com_offset", np.zeros(3) if com_offset is None else com_offset, nb, 3)
        if np.any(sm <= 0) or np.any(sI < 0):
            raise ValidationError("mass_scale", "positive scale factors", sm)
        P = model.body_parameters().copy()
        for i in range(nb):
            if P[i, 0] == 0.0:
                continue  # a massless body stays massless
            m, c, Ic = parameters_to_inertial(P[i])
            P[i] = inertial_to_parameters(sm[i] * m, c + dc[i], sI[i] * Ic)
        return model.with_parameters(P.reshape(-1), name=name)

    @staticmethod
    def payload(model: PinocchioModel, mass, com, inertia, frame):
        frame = model.tool_frame if frame is None else frame
        Rf, pf = model.frame_placement(frame)
        body = model.frame_parent_joint(frame)
        r = pf + Rf @ com
        Ic = Rf @ inertia @ Rf.T
        d = np.zeros(model.n_params)
        d[10 * body:10 * body + 10] = inertial_to_parameters(mass, r, Ic)
        return d

    @classmethod
    def with_payload(cls, model, mass, com, inertia, frame, name):
        d = cls.payload(model, mass, com, inertia, frame)
        return model.with_parameters(model.parameters() + d, name=name)


class _BaseAdapter:
    @staticmethod
    def perturb(model: BaseParameterModel, mass_scale, inertia_scale, com_offset, name):
        full = _adapter(model.full_model).perturb(model.full_model, mass_scale, inertia_scale,
                                                  com_offset, None)
        return model.with_parameters(model.base.to_base(full.parameters()), name=name)

    @staticmethod
    def payload(model: BaseParameterModel, mass, com, inertia, frame):
        d = _adapter(model.full_model).payload(model.full_model, mass, com, inertia, frame)
        return model.base.projection @ d

    @classmethod
    def with_payload(cls, model, mass, com, inertia, frame, name):
        d = cls.payload(model, mass, com, inertia, frame)
        return model.with_parameters(model.parameters() + d, name=name)


class _Planar2RAdapter:
    """The analytic 2R: links along their axes, so CoM offsets are along the link (x of
    ``com_offset``) and a payload sits on link 2's axis at ``L2 + com[0]``."""

    @staticmethod
    def perturb(model: Planar2R, mass_scale, inertia_scale, com_offset, name):
        sm = _per_body("mass_scale", mass_scale, 2)
        sI = sm if inertia_scale is None else _per_body("inertia_scale", inertia_scale, 2)
        dc = _per_body("com_offset", np.zeros(3) if com_offset is None else com_offset, 2, 3)
        if np.any(dc[:, 1:] != 0.0):
            raise ValidationError("com_offset", "offsets along the links only (y = z = 0) for the planar 2R",
                                  dc)
        return dataclasses.replace(model, m1=sm[0] * model.m1, m2=sm[1] * model.m2,
                                   I1=sI[0] * model.I1, I2=sI[1] * model.I2,
                                   Lc1=model.Lc1 + dc[0, 0], Lc2=model.Lc2 + dc[1, 0],
                                   name=name or model.name)

    @staticmethod
    def _loaded(model: Planar2R, mass, com, inertia):
        if np.any(np.asarray(com)[1:] != 0.0):
            raise ValidationError("com", "a payload on link 2's axis (y = z = 0) for the planar 2R",
                                  com)
        xp = model.L2 + float(com[0])
        m2 = model.m2 + mass
        lc2 = (model.m2 * model.Lc2 + mass * xp) / m2
        I2 = (model.I2 + model.m2 * (model.Lc2 - lc2) ** 2 + mass * (xp - lc2) ** 2
              + float(inertia[2, 2]))
        return dataclasses.replace(model, m2=m2, Lc2=lc2, I2=I2)

    @classmethod
    def payload(cls, model: Planar2R, mass, com, inertia, frame):
        if frame not in (None, "tip"):
            raise ValidationError("frame", "None or 'tip' for the planar 2R", frame)
        return cls._loaded(model, mass, com, inertia).parameters() - model.parameters()

    @classmethod
    def with_payload(cls, model: Planar2R, mass, com, inertia, frame, name):
        if frame not in (None, "tip"):
            raise ValidationError("frame", "None or 'tip' for the planar 2R", frame)
        return dataclasses.replace(cls._loaded(model, mass, com, inertia), name=name)


#: Registry: model type -> how to perturb it and attach payloads.
ADAPTERS = {
    PinocchioModel: _PinocchioAdapter,
    BaseParameterModel: _BaseAdapter,
    Planar2R: _Planar2RAdapter,
}


def _adapter(model):
    for cls in type(model).__mro__:
        if cls in ADAPTERS:
            return ADAPTERS[cls]
    raise ValidationError("model", f"a model of a registered type ({[c.__name__ for c in ADAPTERS]})",
                          type(model).__name__)


def _payload_args(mass, com, inertia):
    mass = V.scalar("mass", mass, nonneg=True)
    com = V.array("com", np.zeros(3) if com is None else com, (3,))
    inertia = np.zeros((3, 3)) if inertia is None else V.array("inertia", inertia, (3, 3))
    if np.max(np.abs(inertia - inertia.T), initial=0.0) > 1e-12 * max(1.0, np.abs(inertia).max()):
        raise ValidationError("inertia", "a symmetric 3x3 matrix", inertia)
    return mass, com, inertia


# --------------------------------------------------------------------------- public
def perturbed(model: ManipulatorModel, *, mass_scale=1.0, inertia_scale=None, com_offset=None,
              name: str | None = None) -> ManipulatorModel:
    """A nominal model: per-body mass and inertia scaling and centre-of-mass offsets.

    Parameters
    ----------
    model : ManipulatorModel
        The true model (a registered type, see :data:`ADAPTERS`).
    mass_scale : float or array, shape (n_bodies,)
        Factor on each body's mass (> 0).
    inertia_scale : float or array, shape (n_bodies,), optional
        Factor on each body's inertia about its centre of mass; default ``mass_scale``
        (a uniformly denser body).
    com_offset : array, shape (3,) or (n_bodies, 3), optional
        Shift of each body's centre of mass in its joint frame [m].
    name : str, optional
    """
    return _adapter(model).perturb(model, mass_scale, inertia_scale, com_offset,
                                   name or f"{model.name}-nominal")


def payload_parameters(model: ManipulatorModel, mass: float, com=None, inertia=None,
                       frame: str | None = None) -> np.ndarray:
    """Change of ``model.parameters()`` caused by a rigid payload, shape (n_params,).

    Parameters
    ----------
    mass : float
        Payload mass [kg] (>= 0).
    com : array, shape (3,), optional
        Payload centre of mass in ``frame`` [m]; default the frame's origin.
    inertia : array, shape (3, 3), optional
        Payload inertia about its centre of mass, in ``frame`` axes [kg m^2]; default 0
        (a point mass).
    frame : str, optional
        Frame the payload is fixed in; default the model's tool frame.
    """
    mass, com, inertia = _payload_args(mass, com, inertia)
    return _adapter(model).payload(model, mass, com, inertia, frame)


def with_payload(model: ManipulatorModel, mass: float, com=None, inertia=None,
                 frame: str | None = None, name: str | None = None) -> ManipulatorModel:
    """The model carrying a rigid payload (see :func:`payload_parameters`)."""
    mass, com, inertia = _payload_args(mass, com, inertia)
    return _adapter(model).with_payload(model, mass, com, inertia, frame,
                                        name or f"{model.name}+{mass:g}kg")


def nominal_model(model: ManipulatorModel, error: float = 0.0, *, mass_scale=None,
                  inertia_scale=None, com_offset=None, payload_mass: float = 0.0,
                  name: str | None = None) -> ManipulatorModel:
    """A nominal model "``error`` off" (``nominal_model(panda, 0.3)``: 30 % heavier).

    Every mass and inertia scaled by ``1 + error`` (``error`` > -1; or per body by
    ``mass_scale`` / ``inertia_scale``, which override it, see :func:`perturbed`), centres
    of mass shifted by ``com_offset`` [m], and a point payload of ``payload_mass`` [kg] at
    the tool frame that the true model lacks.
    """
    error = V.scalar("error", error, lo=-0.99)
    ms = 1.0 + error if mass_scale is None else mass_scale
    nom = perturbed(model, mass_scale=ms, inertia_scale=inertia_scale, com_offset=com_offset,
                    name=name or f"{model.name}-nominal")
    payload_mass = V.scalar("payload_mass", payload_mass, nonneg=True)
    if payload_mass:
        nom = with_payload(nom, payload_mass, name=nom.name)
    return nom


def payload_schedule(model: ManipulatorModel, mass: float, t_on: float, t_off: float = np.inf,
                     com=None, inertia=None, frame: str | None = None):
    """The plant's parameters over time with a payload held on ``(t_on, t_off]``.

    Returns a :class:`~tvic.profiles.Piecewise` profile of shape (n_params,) for
    ``simulate(..., plant_params=...)`` (the Python engine evaluates the plant at the
    current parameters; the logged ``V`` uses them too). For the compiled engine it is a
    time-varying ``rho``: the model's compiled functions (``model.compiled()``) take the
    parameters at every call, so the engine passes ``rho(t)``. The jump at ``t_on`` is a declared
    breakpoint of the profile.
    """
    from ..profiles import Constant, Piecewise

    rho = model.parameters()
    d = payload_parameters(model, mass, com, inertia, frame)
    t_on = V.scalar("t_on", t_on, nonneg=True)
    if np.isinf(t_off):
        return Piecewise((t_on,), (Constant(rho), Constant(rho + d)))
    t_off = V.scalar("t_off", t_off)
    if not t_off > t_on:
        raise ValidationError("t_off", f"a time > t_on={t_on}", t_off)
    return Piecewise((t_on, t_off), (Constant(rho), Constant(rho + d), Constant(rho)))
