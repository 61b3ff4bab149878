"""Manipulator models: the interface, the paper's analytic 2R, and URDF robots.

URDF robots (Pinocchio), base parameters and nominal-model mismatch are exported lazily, so
that ``import tvic.models`` does not load Pinocchio.
"""
import importlib

from .base import CompiledModel, ManipulatorModel, ModelFns
from .planar2r import Planar2R

_LAZY = {
    "PinocchioModel": "tvic.models.pinocchio_model",
    "load_robot": "tvic.models.robots",
    "known_robots": "tvic.models.robots",
    "BaseParameterModel": "tvic.models.base_params",
    "nominal_model": "tvic.models.mismatch",
}

__all__ = ["ManipulatorModel", "CompiledModel", "ModelFns", "Planar2R", *_LAZY]


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'tvic.models' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)
