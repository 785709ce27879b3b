"""Adaptive position and kernel-based stiffness controller of the soft arm (pure numpy/math, no FMI).

Public entry points: :class:`~controller.parameters.ControllerParameters` and
:func:`~controller.step.controller_step` with its state helpers.
"""

from .parameters import ControllerParameterError, ControllerParameters
from .step import (
    ControllerInputError,
    ControllerState,
    Diagnostics,
    Measurement,
    ReferenceInputs,
    controller_step,
    initial_state,
    state_from_vector,
    state_to_vector,
)

__all__ = [
    "ControllerInputError",
    "ControllerParameterError",
    "ControllerParameters",
    "ControllerState",
    "Diagnostics",
    "Measurement",
    "ReferenceInputs",
    "controller_step",
    "initial_state",
    "state_from_vector",
    "state_to_vector",
]
