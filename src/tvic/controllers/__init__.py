r"""Controllers: pure functions of ``(t, q, dq, reference, state)``.

A controller is a frozen dataclass of constants. Calling it,

>>> out = controller(t, q, dq, ref, state)          # doctest: +SKIP

returns a :class:`ControlOutput` with the torque, the derivative of its internal state
(the adaptive estimate for MRAC; empty otherwise) and diagnostics. A controller never holds
a simulator, never stores state between calls and never returns a non-finite torque (it
raises :class:`tvic.errors.NumericalError` instead).

Each type compiles itself (:meth:`Controller.compiled`, see :mod:`tvic.controllers.base`):
the Python call and the engine run the same compiled step, whose arithmetic is the one
implementation of each law in :mod:`tvic.controllers.laws`. Types are found through the
registry :data:`CONTROLLERS` (:func:`register`, :func:`controller_type`).

- :class:`MRAC` (:mod:`~tvic.controllers.mrac`): laws (10), (11), (36) with gains (27);
- :class:`ModelBased` (:mod:`~tvic.controllers.model_based`): law (4);
- :class:`Comparison` (:mod:`~tvic.controllers.comparison`): the paper's comparison
  controller as SPEC section 4 reads it, and the worked example of a new type.
"""
from __future__ import annotations

from . import laws
from .base import (CONTROLLERS, CompiledController, ControlOutput, Controller, ImpedanceTask,
                   Reference, ReferenceRecord, check_spd_profile, controller_type, register)
from .comparison import Comparison, comparison_controller
from .model_based import ModelBased
from .mrac import MRAC
from .adaptation import Adaptation, SoftStart, excitation, project_pseudo_inertia

__all__ = ["Reference", "ReferenceRecord", "ImpedanceTask", "ControlOutput", "Controller",
           "CompiledController", "MRAC", "Adaptation", "SoftStart", "excitation",
           "project_pseudo_inertia", "ModelBased", "Comparison", "comparison_controller",
           "CONTROLLERS", "register", "controller_type", "check_spd_profile", "laws"]
