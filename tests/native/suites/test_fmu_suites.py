"""Every test of ``tests/fmus/test_state_machine.py``, ``test_plant_fmu.py`` and ``test_controller_fmu.py``
on the native FMUs (this folder's ``plant_fmu`` and ``controller_fmu``): the same state machine, checks,
messages, outputs and FMU states as the pythonfmu FMUs. Left out: the one test that looks for the Python
code bundled in ``resources/`` (a native FMU has none)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

FMU_TESTS = Path(__file__).resolve().parents[2] / "fmus"
#: tests about the pythonfmu FMU's archive, not its behaviour
NOT_NATIVE = {"test_plant_fmu": {"test_model_description_declares_units_dependencies_and_flags"}}


def _tests(name: str) -> dict[str, object]:
    spec = importlib.util.spec_from_file_location(f"native_suite_{name}", FMU_TESTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    skipped = NOT_NATIVE.get(name, set())
    return {n: f for n, f in vars(module).items() if n.startswith(("test_", "Test")) and n not in skipped}


for _name in ("test_state_machine", "test_plant_fmu", "test_controller_fmu"):
    globals().update(
        {
            (f"Test{_name}__{n}" if n.startswith("Test") else f"{_name}__{n}"): f
            for n, f in _tests(_name).items()
        }
    )
