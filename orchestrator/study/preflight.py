"""The study's checks of a run before anything is touched, on top of :mod:`orchestrator.preflight`.

:func:`prepare_system` is the engine's :func:`orchestrator.preflight.prepare_system` with what the study
ships and knows (:data:`HOOKS`): the scenarios of ``orchestrator/study/scenarios/`` (``default`` when
none is named), the FMUs of ``fmus/`` (built when missing or older than their source), ``--plant`` and
``--controller``, the FMU contract of an instance called ``plant`` or ``controller`` (an FMU of the
other role is named as such), the communication step against the controller's sample period ``T``, and
the parameter values of softarm's own models, checked by their own code before anything is loaded (what
they would refuse only in initialisation: an option's value, lmin >= lmax, an initial angle outside its
joint's range).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, MutableMapping, Sequence
from pathlib import Path
from typing import Any

from ..preflight import Hooks
from ..problems import Problem
from ..system import System
from .runs import DEFAULT_SCENARIO

__all__ = ["HOOKS", "prepare_system"]


def prepare_system(
    scenario: str | None,
    overrides: Sequence[str] = (),
    plant: Path | None = None,
    controller: Path | None = None,
    *,
    fmu_dir: Path | None = None,
    ssp_dir: Path | None = None,
    ssp_allow_outside: bool = False,
    build: bool = True,
    report: Callable[[str], None] | None = None,
    memo: MutableMapping[Any, Any] | None = None,
) -> tuple[System, str]:
    """Check everything a run of the study needs and return the checked system and its label.

    Parameters
    ----------
    scenario
        A shipped scenario name, a ``.toml`` file, an ``.ssp`` archive, or None (the default study).
    overrides
        ``instance.name=value`` (``--set``), applied before the form check.
    plant, controller
        FMUs that replace the scenario's ``plant``/``controller`` instance.
    fmu_dir
        The shipped FMUs' folder, substituted for ``{fmus}``; default ``fmus/``.
    ssp_dir, ssp_allow_outside, build, report, memo
        As for :func:`orchestrator.preflight.prepare_system`.

    Raises
    ------
    orchestrator.preflight.PreflightError
        Listing every problem found.
    """
    from .. import preflight
    from .runs import CONTROLLER, PLANT, default_fmu_dir

    return preflight.prepare_system(
        scenario,
        overrides,
        {PLANT: plant, CONTROLLER: controller},
        hooks=HOOKS,
        fmu_dir=default_fmu_dir() if fmu_dir is None else fmu_dir,
        ssp_dir=ssp_dir,
        ssp_allow_outside=ssp_allow_outside,
        build=build,
        report=report,
        memo=memo,
    )


def _scenarios() -> Mapping[str, Path]:
    from .runs import SCENARIO_DIR, scenario_names

    return {name: SCENARIO_DIR / f"{name}.toml" for name in scenario_names()}


def _build(fmu_dir: Path) -> object:
    from ...fmus.build import build_all

    return build_all(fmu_dir)


def _shipped_names() -> frozenset[str]:
    from ...fmus.build import FMUS

    return frozenset(f"{spec.class_name}.fmu" for spec in FMUS)


def _stale(path: Path) -> bool:
    from .runs import stale_fmus

    return bool(stale_fmus(_one_component(path), path.parent))


def _one_component(path: Path) -> System:
    from ..system import Component, Experiment

    return System(Experiment(1.0, 1.0), (Component("x", path),))


def _check_roles(
    system: System, where: Callable[[str], str], memo: MutableMapping[Any, Any]
) -> list[str | Problem]:
    from .contract import ROLES, check_fmu

    problems: list[str | Problem] = []
    for comp in system.components:
        if comp.name not in ROLES or comp.fmu is None:
            continue
        validation = memo.get(("validation", str(comp.fmu)), [])
        rename = dict(comp.rename)
        report = check_fmu(comp.fmu, comp.name, rename, validation=validation)
        # fmpy's validation is reported by the file check already
        errors = report.of_level("error", besides=("validation",))
        if not errors:
            continue
        label = f"{where(comp.name)} {comp.fmu}"
        (other,) = (r for r in ROLES if r != comp.name)
        if check_fmu(comp.fmu, other, validation=validation).ok:
            problems.append(
                Problem(
                    "role", "", f"{label} is a {other} FMU (it meets the {other} contract), not a {comp.name}"
                )
            )
            continue
        problems += [e.within(f"{label} does not meet the {comp.name} contract") for e in errors]
    return problems


def _check_sample_period(system: System, slaves: Mapping[str, Any]) -> list[str | Problem]:
    """The controller refuses a doStep whose length is not its sample period ``T``."""
    if "controller" not in system.names:
        return []
    comp = system.component("controller")
    var = slaves["controller"].variables.get(comp.fmu_name("T"))
    if var is None or var.causality != "parameter" or var.type != "Real":
        return []
    given = "T" in comp.parameters
    period = comp.parameters["T"] if given else var.start
    if not isinstance(period, int | float) or isinstance(period, bool):
        return []  # a wrong type is a wiring problem, reported there
    step = system.experiment.step
    # the controller's own test (fmus.slave_base.TIME_TOLERANCE, relative to T): refuse only what it refuses
    if abs(step - float(period)) <= 1e-9 * abs(float(period)):
        return []
    source = "set in the scenario" if given else "its default"
    return [
        Problem(
            "experiment",
            "",
            f"experiment.step = {step:g} s differs from the controller's sample period controller.T = "
            f"{float(period):g} s ({source}); the controller refuses a doStep of another length: set both, "
            f"e.g. --set experiment.step={step:g} --set controller.T={step:g}",
        )
    ]


def _check_system(system: System, slaves: Mapping[str, Any]) -> list[str | Problem]:
    return [*_check_sample_period(system, slaves), *_check_models(system)]


def _check_models(system: System) -> list[str | Problem]:
    """softarm's own models (the pythonfmu and the native FMUs alike, known by their model name) refuse
    some values only at initialisation: an option's value, lmin >= lmax, an initial angle outside its
    joint's range, a reference outside it. Their own checks run here on the values a run would set,
    before anything is loaded; a component with a value outside its declared range is reported by
    that check alone (:func:`orchestrator.preflight.range_problems`)."""
    from ...fmus.slave_base import SlaveCallError
    from ..interface import fmu_interface, typed_start
    from ..preflight import range_problems

    problems: list[str | Problem] = []
    for comp in system.components:
        if comp.fmu is None:
            continue
        interface = fmu_interface(comp.fmu)
        check = _MODEL_CHECKS.get(interface.model_name)
        finite = all(math.isfinite(v) for v in comp.parameters.values() if isinstance(v, float))
        if check is None or not finite or range_problems(comp):
            continue  # a value that is not finite, or out of its range, is reported as such
        variables = interface.variables
        values = {
            v.name: typed_start(v.start, v.type) for v in variables.values() if v.causality == "parameter"
        }
        for name, value in comp.parameters.items():
            var = variables.get(comp.fmu_name(name))
            if var is not None:
                values[var.name] = (
                    float(value) if var.type == "Real" and not isinstance(value, str) else value
                )
        try:
            check(values, system.experiment.start)
        except KeyError:  # another version of the model, with other variables: its FMU will say
            continue
        except (ValueError, SlaveCallError) as exc:
            message = " ".join(str(exc).split())
            named = message.split(" ", 1)[0] in values  # "m1 = ...": the parameter is named first
            problems.append(
                Problem("parameter", "", f"{comp.name}.{message}" if named else f"{comp.name}: {message}")
            )
    return problems


def _check_plant(values: Mapping[str, Any], start: float) -> None:
    from ...fmus.plant_fmu import check_parameters

    check_parameters(values)


def _check_controller(values: Mapping[str, Any], start: float) -> None:
    from ...fmus.controller_fmu import parameters_from_values

    parameters_from_values(dict(values), start)


def _check_pulse(values: Mapping[str, Any], start: float) -> None:
    from ...stimuli.pulse import Pulse

    for i in (1, 2):
        Pulse(values["start"], values["duration"], values[f"amplitude{i}"], values["period"])


#: the model name of each of softarm's FMUs (pythonfmu and native), and its check of parameter values
_MODEL_CHECKS: Mapping[str, Callable[[Mapping[str, Any], float], None]] = {
    "SoftArmPlant": _check_plant,
    "SoftArmController": _check_controller,
    "TorquePulse": _check_pulse,
}


HOOKS = Hooks(
    scenarios=_scenarios,
    default_scenario=DEFAULT_SCENARIO,
    fmus=_shipped_names,
    stale=_stale,
    build=_build,
    instances=_check_roles,
    system=_check_system,
)
