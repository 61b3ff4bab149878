"""tvic: adaptive (MRAC) time-varying impedance control of robot manipulators.

Implements Liang et al. (2022), "An Adaptive Time-Varying Impedance Controller for
Manipulators" (Front. Neurorobot. 16:789842): the MRAC law with the Theorem 2 gains, the
model-based law it improves on, the paper's comparison controller, simulation, stability
checks and the paper's study.

Submodules are imported lazily so that ``import tvic`` is fast.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "Planar2R": "tvic.models",
    "ManipulatorModel": "tvic.models",
    "MRAC": "tvic.controllers",
    "ModelBased": "tvic.controllers",
    "ImpedanceTask": "tvic.controllers",
    "comparison_controller": "tvic.controllers",
    "simulate": "tvic.simulation",
    "SimulationResult": "tvic.simulation",
    "paper_scenario": "tvic.paper",
    "load_robot": "tvic.models.robots",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'tvic' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)


def __dir__():
    return __all__
