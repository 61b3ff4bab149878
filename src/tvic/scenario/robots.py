"""The [robot] table: building the plant, its nominal model and a payload schedule.

Robots by name come from a registry: ``"planar2r"`` is the paper's analytic 2R
(:class:`tvic.models.Planar2R`, compiled kernels, the numbers of :func:`tvic.paper_scenario`);
every other name and every URDF path goes through :func:`tvic.load_robot` (Pinocchio).
"""
from __future__ import annotations

import numpy as np

from ..errors import TvicError

__all__ = ["build_robot", "nominal_parameters", "ANALYTIC_ROBOTS"]

_URDF_ONLY_ROBOT = ("locked_joints", "base_parameters")
_INERTIA_NOMINAL = ("mass_scale", "inertia_scale", "com_offset", "payload_mass")


def _skip():
    from .building import Skip

    return Skip()


def _planar2r(spec, b):
    from ..models import Planar2R

    for key in _URDF_ONLY_ROBOT:
        if getattr(spec, key):
            b.err(f"robot.{key}: only for URDF robots, not for 'planar2r'")
    g = 0.0
    if spec.gravity is not None:
        if np.ndim(spec.gravity) != 0 or not spec.gravity >= 0:
            b.err(f"robot.gravity: expected a number >= 0 [m/s^2] (in-plane gravity of the "
                  f"planar 2R), got {spec.gravity!r}")
            raise _skip()
        g = float(spec.gravity)
    params = spec.parameters.model_dump() if spec.parameters is not None else {}
    plant = Planar2R(g=g, **params)
    return plant, {"gravity": g, "parameters": {k: getattr(plant, k) for k in
                                                ("m1", "m2", "L1", "L2", "Lc1", "Lc2", "I1", "I2")}}


#: Robots with analytic models (compiled kernels), by scenario name.
ANALYTIC_ROBOTS = {"planar2r": _planar2r}


def _check_size(path, b):
    """URDF files are capped like every file a scenario reads."""
    from .reading import MAX_FILE_BYTES

    try:
        size = path.stat().st_size
    except (OSError, ValueError) as exc:  # missing, a symlink loop, a NUL byte
        b.err(f"robot.urdf: cannot read {str(path)!r}: {getattr(exc, 'strerror', None) or exc}")
        raise _skip() from None
    if size > MAX_FILE_BYTES:
        b.err(f"robot.urdf: expected a file of at most {MAX_FILE_BYTES} bytes, got {size} "
              f"bytes ({str(path)!r})")
        raise _skip()


def build_robot(spec, b):
    """``(plant, resolved entries)`` for a validated :class:`~tvic.scenario.schema.RobotSpec`."""
    if spec.name is not None and spec.name in ANALYTIC_ROBOTS:
        return ANALYTIC_ROBOTS[spec.name](spec, b)
    from ..models.robots import load_robot

    if spec.parameters is not None:
        b.err("robot.parameters: only for 'planar2r' (URDF robots take their inertias from "
              "the URDF)")
    opts = {}
    if spec.locked_joints:
        opts["locked_joints"] = tuple(spec.locked_joints)
    if spec.gravity is not None:
        g = np.asarray(spec.gravity, dtype=float)
        if g.ndim == 0:
            g = np.array([0.0, 0.0, -float(g)])
        if g.shape != (3,):
            b.err(f"robot.gravity: expected a number g or a 3-vector [m/s^2], got shape {g.shape}")
            raise _skip()
        opts["gravity"] = g
    extra = {}
    if spec.urdf is not None:
        path = b.relative_path("robot.urdf", spec.urdf, allow_absolute=True)
        if path is None:
            raise _skip()
        _check_size(path, b)
        plant = load_robot(path, **opts)
        extra["urdf"] = str(path)
    else:
        from ..models.robots import known_robots

        names = sorted(set(ANALYTIC_ROBOTS) | set(known_robots()))
        if spec.name.strip().lower() not in names:
            import difflib

            hint = difflib.get_close_matches(spec.name.strip().lower(), names, n=1)
            b.err(f"robot.name: expected a registered robot ({', '.join(names)}), got "
                  f"{spec.name!r}" + (f" (did you mean {hint[0]!r}?)" if hint else "")
                  + "; a URDF file goes in robot.urdf, as a path inside the scenario's folder")
            raise _skip()
        plant = load_robot(spec.name.strip().lower(), **opts)
    # the gravity of the URDF model (a BaseParameterModel has no gravity_vector of its own)
    extra["gravity"] = [float(x) for x in plant.gravity_vector]
    if spec.base_parameters:
        from ..models.base_params import BaseParameterModel, base_parameters

        plant = BaseParameterModel(plant, base_parameters(plant, seed=b.seed))
    return plant, extra


def nominal_parameters(plant, robot_spec, spec, b):
    """``(nominal rho, plant parameter profile or None)`` from [robot.nominal] and
    [robot.payload] (:mod:`tvic.models.mismatch` for inertia-level mismatch and payloads)."""
    rho = plant.parameters()
    p = plant.n_params
    if spec.rho is not None:
        nominal = b.vector("robot.nominal.rho", spec.rho, p)
    else:
        scale = b.vector("robot.nominal.scale", spec.scale, p, positive=True)
        nominal = rho * scale
    keys = [k for k in _INERTIA_NOMINAL if getattr(spec, k) is not None]
    if keys:
        nominal = _inertia_mismatch(plant, nominal, spec, keys, b)
    plant_params = None
    if robot_spec.payload is not None:
        plant_params = _payload_schedule(plant, robot_spec.payload, b)
    return nominal, plant_params


def _inertia_mismatch(plant, nominal, spec, keys, b):
    from ..models import mismatch as mm

    model = plant
    if not np.array_equal(nominal, plant.parameters()):
        if not hasattr(plant, "with_parameters"):
            b.err(f"robot.nominal: {', '.join(keys)} cannot be combined with scale or rho for "
                  f"'{plant.name}'")
            raise _skip()
        model = plant.with_parameters(nominal)
    try:
        if any(getattr(spec, k) is not None for k in ("mass_scale", "inertia_scale", "com_offset")):
            com = None
            if spec.com_offset is not None:
                com = np.asarray(spec.com_offset, dtype=float)
            model = mm.perturbed(model, mass_scale=1.0 if spec.mass_scale is None else spec.mass_scale,
                                 inertia_scale=spec.inertia_scale, com_offset=com)
        if spec.payload_mass:
            model = mm.with_payload(model, spec.payload_mass)
    except TvicError as exc:
        b.err(f"robot.nominal: {exc}")
        raise _skip() from None
    return model.parameters()


def _payload_schedule(plant, spec, b):
    from ..models import mismatch as mm

    com = b.vector("robot.payload.com", spec.com, 3)
    if spec.t_release is not None and not spec.t_release > spec.t_pick:
        b.err(f"robot.payload.t_release: expected a time > t_pick = {spec.t_pick} [s], got "
              f"{spec.t_release}")
        raise _skip()
    try:
        return mm.payload_schedule(plant, spec.mass, spec.t_pick,
                                   np.inf if spec.t_release is None else spec.t_release,
                                   com)  # 5th argument: payload centre of mass, tool frame
    except TvicError as exc:
        b.err(f"robot.payload: {exc}")
        raise _skip() from None
