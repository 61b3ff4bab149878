"""Robots by name, or any URDF by path: :func:`load_robot`.

Known names (:data:`ROBOTS`):

- ``"planar2r"``: the paper's planar 2R (Table 1), from the URDF shipped with tvic
  (``tvic/data/planar2r.urdf``); horizontal by default (gravity normal to the plane, so
  ``N = 0`` as in the paper).
- ``"panda"``: Franka Emika Panda, 7 DOF, fingers locked (closed), from the
  example-robot-data models (optional extra ``pip install tvic[robots]``).
- ``"ur5"``: Universal Robots UR5, 6 DOF, from the same models.

>>> from tvic import load_robot                             # doctest: +SKIP
>>> panda = load_robot("panda")                             # doctest: +SKIP
>>> arm = load_robot("path/to/arm.urdf", locked_joints=["gripper"])   # doctest: +SKIP
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Callable

from ..errors import MissingDependencyError, ValidationError
from .pinocchio_model import PinocchioModel

__all__ = ["load_robot", "known_robots", "ROBOTS", "RobotEntry", "example_robot_data_dir",
           "shipped_urdf"]

#: Options every loader accepts (passed to :meth:`PinocchioModel.from_urdf`).
OPTIONS = ("locked_joints", "lock_configuration", "gravity", "name", "continuous", "tool_frame")

_ERD_SUBDIR = ("share", "example-robot-data", "robots")


def shipped_urdf(filename: str) -> Path:
    """Path of a URDF shipped in ``tvic/data``."""
    p = Path(str(resources.files("tvic").joinpath("data", filename)))
    if not p.is_file():  # pragma: no cover - broken installation
        raise MissingDependencyError(f"tvic's data file {filename} is missing: reinstall tvic")
    return p


def example_robot_data_dir() -> Path:
    """Directory of the example-robot-data models (``.../robots``).

    Looks in the installed ``example-robot-data`` wheel (cmeel layout), in the Python
    loaders' ``example_robot_data.path`` module, and under ``sys.prefix`` (conda,
    robotpkg).

    Raises
    ------
    MissingDependencyError
        When none is found, naming the extra to install.
    """
    candidates = []
    try:
        from importlib.metadata import PackageNotFoundError, distribution

        try:
            dist = distribution("example-robot-data")
            candidates.append(Path(str(dist.locate_file(Path("cmeel.prefix", *_ERD_SUBDIR)))))
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover
        pass
    try:
        from example_robot_data.path import EXAMPLE_ROBOT_DATA_MODEL_DIR  # older loaders

        candidates.append(Path(EXAMPLE_ROBOT_DATA_MODEL_DIR))
    except Exception:
        pass
    candidates.append(Path(sys.prefix, *_ERD_SUBDIR))
    env = os.environ.get("EXAMPLE_ROBOT_DATA_MODEL_DIR")
    if env:
        candidates.insert(0, Path(env))
    for c in candidates:
        if c.is_dir():
            return c
    raise MissingDependencyError(
        "this robot's model comes from the example-robot-data package, which is not "
        "installed: pip install tvic[robots]  (or pip install example-robot-data)")


def _erd_urdf(*parts) -> Path:
    p = example_robot_data_dir().joinpath(*parts)
    if not p.is_file():
        raise MissingDependencyError(
            f"{'/'.join(parts)} is not in the installed example-robot-data; "
            "pip install -U tvic[robots]")
    return p


def _planar2r(**opt) -> PinocchioModel:
    opt.setdefault("name", "planar2r")
    opt.setdefault("tool_frame", "tip")
    return PinocchioModel.from_urdf(shipped_urdf("planar2r.urdf"), **opt)


def _panda(**opt) -> PinocchioModel:
    opt.setdefault("locked_joints", ("panda_finger_joint1", "panda_finger_joint2"))
    opt.setdefault("name", "panda")
    opt.setdefault("tool_frame", "panda_hand_tcp")
    return PinocchioModel.from_urdf(_erd_urdf("panda_description", "urdf", "panda.urdf"), **opt)


def _ur5(**opt) -> PinocchioModel:
    opt.setdefault("name", "ur5")
    opt.setdefault("tool_frame", "tool0")
    return PinocchioModel.from_urdf(_erd_urdf("ur_description", "urdf", "ur5_robot.urdf"), **opt)


@dataclass(frozen=True)
class RobotEntry:
    """A robot known by name."""

    name: str
    description: str
    loader: Callable[..., PinocchioModel]
    extra: str | None = None  #: optional extra that provides the model, if any


#: Registry of robots known by name.
ROBOTS: dict[str, RobotEntry] = {
    "planar2r": RobotEntry("planar2r", "the paper's planar 2R (Table 1), shipped URDF", _planar2r),
    "panda": RobotEntry("panda", "Franka Emika Panda, 7 DOF, fingers locked", _panda, "robots"),
    "ur5": RobotEntry("ur5", "Universal Robots UR5, 6 DOF", _ur5, "robots"),
}


def known_robots() -> list[str]:
    """Names :func:`load_robot` accepts."""
    return sorted(ROBOTS)


def load_robot(name_or_urdf_path, **options) -> PinocchioModel:
    """A manipulator model by name (:data:`ROBOTS`) or from a URDF file.

    Parameters
    ----------
    name_or_urdf_path : str or Path
        A known name (``"planar2r"``, ``"panda"``, ``"ur5"``) or a path to a URDF.
    **options
        Passed to :meth:`PinocchioModel.from_urdf`: ``locked_joints``,
        ``lock_configuration``, ``gravity`` (shape (3,) [m/s^2]), ``name``,
        ``continuous`` ("error" or "revolute"), ``tool_frame``.

    Returns
    -------
    PinocchioModel
        With ``n_dof``, ``mass_matrix(q)``, ``coriolis(q, dq)``, ``gravity(q)``,
        ``regressor(q, dq, dqr, ddqr)``, ``parameters()`` (Pinocchio's), ``compiled()``
        (the compiled kernels over its kinematic tree, for the compiled engine) and
        ``frame_pose(frame, q)`` / ``frame_jacobian(frame, q)``.

    Raises
    ------
    ValidationError
        Unknown name (the message lists the known ones) or unknown option.
    MissingDependencyError
        The robot needs an optional extra (``pip install tvic[robots]``).
    URDFError
        The URDF is missing, malformed, has joints tvic cannot control, a closed chain or
        a link whose inertia is not physical (the joint is named).
    """
    bad = sorted(set(options) - set(OPTIONS))
    if bad:
        raise ValidationError("options", f"keyword options among {list(OPTIONS)}", bad)
    if isinstance(name_or_urdf_path, str) and name_or_urdf_path.strip().lower() in ROBOTS:
        return ROBOTS[name_or_urdf_path.strip().lower()].loader(**options)
    if isinstance(name_or_urdf_path, Path) or (
            isinstance(name_or_urdf_path, str)
            and (name_or_urdf_path.lower().endswith((".urdf", ".xml")) or os.sep in name_or_urdf_path
                 or "/" in name_or_urdf_path or Path(name_or_urdf_path).exists())):
        return PinocchioModel.from_urdf(name_or_urdf_path, **options)
    raise ValidationError("name_or_urdf_path",
                          f"a known robot name ({', '.join(known_robots())}) or a path to a URDF file",
                          name_or_urdf_path)
