"""Why the study leaves inputs unconnected: held at their start values on purpose, not forgotten.

Two kinds are intended:

- the optional inputs of the plant and controller contracts (the plant's external torques: 0 unless a
  disturbance is connected), with the contract's own words for what their absence means;
- the reference inputs of softarm's controller (``q1_ref`` ... ``S2_ref``) while its
  ``reference_source`` is not ``input``: it does not read them, it makes its own references.

Every other unconnected input may be a forgotten wire: ``softarm run`` warns about those, and
metadata.json's ``held_inputs`` gives every held input with its start value and why
(:func:`orchestrator.provenance.unconnected_inputs`).
"""

from __future__ import annotations

from ..provenance import NO_REASON, unconnected_inputs
from ..system import System

__all__ = ["held_reasons", "unintended_inputs"]

#: the model name of softarm's controller (its pythonfmu and its native FMU)
_CONTROLLER_MODEL = "SoftArmController"


def held_reasons(system: System) -> dict[str, dict[str, str]]:
    """``{instance: {FMU input name: why it is left unconnected}}`` for the inputs the study leaves so on
    purpose (see the module docstring); whether they are connected is not looked at here."""
    from ...fmus.controller_fmu import REFERENCE_INPUTS
    from ..interface import fmu_interface, typed_start
    from .contract import CONTRACTS

    reasons: dict[str, dict[str, str]] = {}
    for comp in system.components:
        found: dict[str, str] = {}
        for signal in CONTRACTS.get(comp.name, ()):
            if signal.causality == "input" and not signal.required:
                found[comp.fmu_name(signal.name)] = f"optional: {signal.absent}"
        if comp.fmu is not None and fmu_interface(comp.fmu).model_name == _CONTROLLER_MODEL:
            option = fmu_interface(comp.fmu).variables.get("reference_source")
            default = typed_start(option.start, option.type) if option is not None else None
            source = comp.parameters.get("reference_source", default)
            if source != "input":
                for name in REFERENCE_INPUTS:
                    found[name] = f"not read: reference_source = {source!r} (the controller's own references)"
        if found:
            reasons[comp.name] = found
    return reasons


def unintended_inputs(system: System) -> list[str]:
    """``instance.input`` of every unconnected input that the study does not leave so on purpose."""
    held = unconnected_inputs(system, held_reasons(system))
    return [
        f"{inst}.{name}"
        for inst, inputs in held.items()
        for name, v in inputs.items()
        if v["why"] == NO_REASON
    ]
