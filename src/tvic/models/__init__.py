"""Manipulator models: the interface, the paper's analytic 2R, and URDF robots."""
from .base import ManipulatorModel, ModelKernels
from .planar2r import Planar2R

__all__ = ["ManipulatorModel", "ModelKernels", "Planar2R"]
