"""Every check of a run before anything is touched (``softarm run``, ``softarm export-ssp``).

:func:`prepare_system` turns the command line (scenario, ``--set`` overrides, ``--plant`` and
``--controller``) into a checked :class:`~orchestrator.system.System`, or raises one
:class:`PreflightError` listing every problem it found, one line each, naming the file or value. Nothing
is written before it returns: not the output folder, and not ``fmus/`` unless every problem found so far
is none and shipped FMUs are missing or stale (they are then built, and checked like the others).

The checks, in order (each level lists all its problems; a level that needs the previous one's result
runs only when that one found none; a bad experiment alone does not stop levels 2 and 3 and the wiring,
which are then checked with a stand-in experiment):

1. the scenario: found, a regular file, readable, at most :data:`MAX_TOML_BYTES`, UTF-8, TOML (or an
   SSP archive within its limits); ``--set`` applied to the data *before* the form check, so a key given
   by ``--set`` need not be in the file; the form of every section (all problems at once); every Real
   parameter value finite;
2. the FMU files: every path exists (a missing one is reported, never built, unless it is one of the
   shipped FMUs in ``fmus/``); each is a zip within the limits of :mod:`orchestrator.archive` (the
   number of members, their sizes, no absolute, ``..`` or symbolic-link member) whose members pass
   their CRC check, holds a modelDescription.xml that parses, declares FMI 2.0 co-simulation or model
   exchange or FMI 3.0 co-simulation, passes fmpy's validation, and has a binary for this platform that
   loads **in a child process** (so a truncated or foreign library cannot take this process down) and
   exports the functions the master calls (:func:`required_functions`); whether a component's
   ``interface`` is one its FMU has is checked with the wiring;
3. the application's checks of its instances (:attr:`Hooks.instances`, e.g. an interface contract);
4. the wiring (:func:`orchestrator.wiring.resolve`, every problem), every parameter value against the
   min/max its FMU declares (:func:`range_problems`), the application's checks of the wired system
   (:attr:`Hooks.system`), and the size of the run (:func:`orchestrator.master.check_size`).

The overrides are checked with level 1: one given twice is refused (which value wins is no choice to
make silently), and one without its instance (``m1=2``) names the instances whose FMUs have such a
parameter, once their model descriptions can be read.

What an application ships (its scenarios by name, its FMUs and how to build them) and what it checks
on top come in as :class:`Hooks`; without them only the generic checks run.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from collections.abc import Callable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .archive import ArchiveLimits, directory_problem
from .errors import OrchestratorError, WiringError, did_you_mean
from .problems import Problem, problems_of
from .system import Component, System

if TYPE_CHECKING:
    from .interface import FMUInterface

__all__ = [
    "LOAD_TIMEOUT",
    "MAX_TOML_BYTES",
    "Hooks",
    "PreflightError",
    "binary_member",
    "check_fmu_file",
    "fmu_file_problems",
    "load_command",
    "load_failure",
    "prepare_system",
    "range_problems",
    "validate_fmu",
]

#: seconds a child process may take to load one FMU binary
LOAD_TIMEOUT = 120.0
#: the largest scenario file read [bytes]
MAX_TOML_BYTES = 16 << 20
#: the FMI 2.0 functions every binary must export
_FMI2_FUNCTIONS = (
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2GetReal",
    "fmi2SetReal",
)
#: and those of co-simulation (an FMU that has it) or of model exchange (an FMU that has only that)
_FMI2_CS_FUNCTIONS = (*_FMI2_FUNCTIONS, "fmi2DoStep")
_FMI2_ME_FUNCTIONS = (
    *_FMI2_FUNCTIONS,
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetNominalsOfContinuousStates",
)
#: the FMI 3.0 functions a binary must export for the master's calls (FMI 3.0 has every binary export
#: all its functions): those of both interfaces, and those of co-simulation (an FMU that has it) or of
#: model exchange (an FMU that has only that)
_FMI3_FUNCTIONS = (
    "fmi3FreeInstance",
    "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode",
    "fmi3Terminate",
    "fmi3GetFloat64",
    "fmi3SetFloat64",
    "fmi3EnterEventMode",
    "fmi3UpdateDiscreteStates",
)
_FMI3_CS_FUNCTIONS = (
    "fmi3InstantiateCoSimulation",
    *_FMI3_FUNCTIONS,
    "fmi3DoStep",
    "fmi3EnterStepMode",
    "fmi3SetClock",
)
_FMI3_ME_FUNCTIONS = (
    "fmi3InstantiateModelExchange",
    *_FMI3_FUNCTIONS,
    "fmi3EnterContinuousTimeMode",
    "fmi3CompletedIntegratorStep",
    "fmi3SetTime",
    "fmi3SetContinuousStates",
    "fmi3GetContinuousStates",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3GetNominalsOfContinuousStates",
)
#: the FMI versions the master runs (co-simulation and model exchange)
_RUN_VERSIONS = ("2.0", "3.0")
# run in a child: unpack the FMU's binaries into a folder the parent made (and removes, even if the child
# dies), or take the folder the FMU was unpacked into, dlopen its binary, look up the functions (argv:
# folder, fmu or its unpacked folder, member, names...)
_LOAD_SCRIPT = """
import ctypes, os, sys, zipfile
tmp, fmu, member, names = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
if os.path.isdir(fmu):
    tmp = fmu
else:
    with zipfile.ZipFile(fmu) as zf:  # the binaries only: loading one reads nothing else
        zf.extractall(tmp, [n for n in zf.namelist() if n.startswith("binaries/")])
try:
    lib = ctypes.CDLL(os.path.join(tmp, member))
except OSError as exc:
    print(" ".join(str(exc).split()))
    sys.exit(3)
missing = [n for n in names if not hasattr(lib, n)]
if missing:
    print("it does not export " + ", ".join(missing))
    sys.exit(4)
"""


class PreflightError(OrchestratorError):
    """What keeps a run from starting: every problem found, one line each.

    Parameters
    ----------
    problems
        The problems (a plain sentence is a problem of kind ``"scenario"``).

    Attributes
    ----------
    records
        The problems as :class:`~orchestrator.problems.Problem` records.
    problems
        Their lines, one sentence each, naming the file or value concerned.
    """

    def __init__(self, problems: Sequence[str | Problem]) -> None:
        self.records: tuple[Problem, ...] = tuple(problems_of("scenario", problems))
        self.problems: tuple[str, ...] = tuple(str(p) for p in self.records)
        super().__init__("\n".join(self.problems))


def _no_scenarios() -> Mapping[str, Path]:
    return {}


def _no_fmus() -> frozenset[str]:
    return frozenset()


def _never_stale(path: Path) -> bool:
    return False


def _no_instance_checks(
    system: System, where: Callable[[str], str], memo: MutableMapping[Any, Any]
) -> list[str]:
    return []


def _no_system_checks(system: System, slaves: Mapping[str, Any]) -> list[str]:
    return []


@dataclass(frozen=True)
class Hooks:
    """What an application ships and checks on top of the generic checks (default: nothing).

    Attributes
    ----------
    scenarios
        ``scenarios() -> {name: TOML file}``: the scenarios a run may name.
    default_scenario
        The scenario of a run that names none (None: a scenario must be given).
    fmus
        ``fmus() -> file names``: the FMUs that ``build`` writes into ``fmu_dir``. Such a file may be
        missing or stale: it is then built, not reported.
    stale
        ``stale(path) -> bool``: the shipped FMU at ``path`` is older than its source.
    build
        ``build(fmu_dir)``: builds the shipped FMUs (None: they cannot be built here).
    instances
        ``instances(system, where, memo) -> problems``: level 3; ``where(instance)`` names where the
        instance's FMU was given, ``memo[("validation", str(fmu))]`` holds fmpy's validation findings.
    system
        ``system(system, slaves) -> problems``: level 4, once the wiring resolves (``slaves`` read
        the model descriptions only).
    """

    scenarios: Callable[[], Mapping[str, Path]] = _no_scenarios
    default_scenario: str | None = None
    fmus: Callable[[], frozenset[str]] = _no_fmus
    stale: Callable[[Path], bool] = _never_stale
    build: Callable[[Path], object] | None = None
    instances: Callable[[System, Callable[[str], str], MutableMapping[Any, Any]], list[str | Problem]] = (
        _no_instance_checks
    )
    system: Callable[[System, Mapping[str, Any]], list[str | Problem]] = _no_system_checks


def prepare_system(
    scenario: str | None,
    overrides: Sequence[str] = (),
    swaps: Mapping[str, Path | None] | None = None,
    *,
    hooks: Hooks | None = None,
    fmu_dir: Path | None = None,
    ssp_dir: Path | None = None,
    ssp_allow_outside: bool = False,
    build: bool = True,
    report: Callable[[str], None] | None = None,
    memo: MutableMapping[Any, Any] | None = None,
) -> tuple[System, str]:
    """Check everything a run needs and return the checked system and its label.

    Parameters
    ----------
    scenario
        A shipped scenario name (``hooks.scenarios``), a ``.toml`` file, an ``.ssp`` archive, or None
        (``hooks.default_scenario``).
    overrides
        ``instance.name=value`` (``--set``), applied before the form check.
    swaps
        ``{instance: FMU}``: FMUs that replace an instance's FMU (given as ``--<instance>``; None: kept).
    hooks
        What the application ships and checks on top (default: nothing).
    fmu_dir
        The shipped FMUs' folder, substituted for ``{fmus}`` (None: no such placeholder).
    ssp_dir
        Where an SSP archive is unpacked (the caller removes it, or keeps it on request); default a new
        temporary folder.
    ssp_allow_outside
        Accept SSP component sources outside the archive.
    build
        Build the shipped FMUs that are missing or older than their source (else: a problem).
    report
        Called with a line for the user (the build); default: nothing.
    memo
        A dict shared by the checks of several systems of one command (e.g. a run and its companion),
        so that each FMU file is checked once.

    Raises
    ------
    PreflightError
        Listing every problem found.
    """
    swaps = swaps or {}
    hooks = hooks or Hooks()
    try:
        memo = {} if memo is None else memo
        lines: list[str] = []  # the scenario's problems, as its readers report them
        loaded = _scenario_data(scenario, hooks, overrides, ssp_dir, ssp_allow_outside, lines)
        if loaded is None:
            raise PreflightError(problems_of("scenario", lines))
        data, label, base_dir = loaded
        swapped: dict[str, str] = {}
        for role, path in swaps.items():
            if path is not None:
                _swap(data, role, path, swapped, lines)
        lines += _repeated_overrides(overrides)
        bare = [o for o in overrides if _names_no_instance(o)]  # "m1=2": said with the instances known
        given = [o for o in overrides if o not in bare]
        system, experiment_ok = _form(data, given, base_dir, fmu_dir, lines)
        problems: list[Problem] = problems_of("scenario", lines)
        if system is None:
            raise PreflightError([*problems, *(_bare_override(o, None) for o in bare)])
        problems += [_bare_override(o, system) for o in bare]
        problems += [  # an FMU would refuse these only in initialisation, after the output folder is touched
            Problem("parameter", f"{c.name}.{name} = {value!r}", "a parameter value must be finite")
            for c in system.components
            for name, value in c.parameters.items()
            if isinstance(value, float) and not math.isfinite(value)
        ]

        def where(name: str) -> str:
            if name in swapped:
                return swapped[name]
            if scenario is not None and str(scenario).endswith(".ssp"):  # not the unpacked copy's path
                return f"{scenario}: component '{name}'"
            return f"components.{name}.fmu"

        shipped = hooks.fmus() if fmu_dir is not None else frozenset()
        to_build: list[Path] = []
        existing: list[tuple[str, Path]] = []
        fmu_problems: list[Problem] = []
        for comp in system.components:
            if comp.fmu is None:
                fmu_problems.append(Problem("scenario", "", f"components.{comp.name}.fmu is required"))
                continue
            path = Path(comp.fmu)
            ours = path.parent == fmu_dir and path.name in shipped
            problem = _file_problem(path)
            if problem is not None and not (ours and problem == "no such file"):
                fmu_problems.append(Problem("file", f"{where(comp.name)} {path}", problem))
            elif ours and (problem is not None or hooks.stale(path)):
                to_build.append(path)
            else:
                existing.append((comp.name, path))
        fmu_problems += _check_files([(where(n), p) for n, p in existing], memo)
        problems += fmu_problems
        if fmu_problems or (to_build and problems):  # no build while anything else is wrong
            raise PreflightError(problems)
        if to_build:
            if not build or hooks.build is None:
                raise PreflightError(
                    [
                        Problem("build", str(p), "missing or older than its source; run `softarm build`")
                        for p in to_build
                    ]
                )
            if report is not None:
                names = ", ".join(sorted({p.name for p in to_build}))
                report(f"building the FMUs into {fmu_dir} (missing or older than their source: {names})")
            try:
                hooks.build(fmu_dir)
            except Exception as exc:  # pythonfmu, a compiler, a full disk: one line naming the folder
                raise PreflightError(
                    [
                        Problem(
                            "build",
                            f"building the FMUs into {fmu_dir} failed",
                            f"{type(exc).__name__}: {_one_line(str(exc))}",
                        )
                    ]
                ) from exc
            for path in to_build:
                memo.pop(("file", str(path)), None)
            problems += _check_files([(where(c.name), Path(c.fmu)) for c in system.components], memo)
            if problems:
                raise PreflightError(problems)

        role_problems = problems_of("role", hooks.instances(system, where, memo))
        problems += role_problems
        # the wiring of an FMU in the wrong role would only repeat its contract problems
        if not role_problems:
            problems += _check_run(system, where, hooks, experiment_ok)
        if problems:
            raise PreflightError(problems)
        return system, label
    except PreflightError as exc:
        if ssp_dir is None:
            raise
        # an SSP's FMUs are named by their place in the archive, not by the temporary copy's path
        prefix = f"{Path(os.path.abspath(ssp_dir))}{os.sep}"
        raise PreflightError(
            [
                Problem(p.kind, p.where.replace(prefix, ""), p.message.replace(prefix, ""), p.level)
                for p in exc.records
            ]
        ) from None


# ------------------------------------------------------------------------------- 1. the scenario
def _scenario_data(
    spec: str | None,
    hooks: Hooks,
    overrides: Sequence[str],
    ssp_dir: Path | None,
    allow_outside: bool,
    problems: list[str],
) -> tuple[dict[str, Any], str, Path | None] | None:
    """``(raw data, label, folder relative FMU paths are resolved against)``, or None (problems)."""
    from .errors import SystemDescriptionError
    from .ssp import SSPError, load_ssp_data
    from .system import read_system_text

    shipped = hooks.scenarios()
    if spec is None and hooks.default_scenario is None:
        problems.append("no scenario given: give a .toml file or an .ssp archive")
        return None
    name = hooks.default_scenario if spec is None else str(spec)
    path = shipped[name] if name in shipped else Path(name)
    label = name if name in shipped else path.name
    if path.suffix not in (".toml", ".ssp"):
        names = f"one of {', '.join(shipped)}, " if shipped else ""
        hint = did_you_mean(name, shipped) if shipped else ""
        problems.append(f"no scenario {name!r}{hint}: give {names}a .toml file or an .ssp archive")
        return None
    problem = _file_problem(
        path, folder_ok=path.suffix == ".ssp", limit=MAX_TOML_BYTES if path.suffix == ".toml" else None
    )
    if problem is not None:
        problems.append(f"scenario {path}: {problem}")
        return None
    if path.suffix == ".ssp":
        try:
            data = load_ssp_data(path, extract_dir=ssp_dir, allow_outside=allow_outside)
        except SSPError as exc:
            problems.append(_one_line(str(exc)))
            return None
        experiment = data.get("experiment", {})
        given = {o.partition("=")[0].strip() for o in overrides}
        wanted = (("stop", "stopTime of ssd:DefaultExperiment"), ("step", "fixed step (OSP annotation)"))
        for key, what in wanted:
            if key not in experiment and f"experiment.{key}" not in given:
                problems.append(f"{path}: no {what}; give it with --set experiment.{key}=...")
        return (data, label, None) if not problems else None
    try:
        data = tomllib.loads(read_system_text(path))
    except SystemDescriptionError as exc:
        problems.append(_one_line(str(exc)))
        return None
    except tomllib.TOMLDecodeError as exc:
        problems.append(f"{path}: invalid TOML: {_one_line(str(exc))}")
        return None
    except RecursionError:
        problems.append(f"{path}: invalid TOML: nested too deeply")
        return None
    return data, label, Path(os.path.abspath(path)).parent


def _swap(data: dict[str, Any], role: str, path: Path, swapped: dict[str, str], problems: list[str]) -> None:
    comps = data.get("components")
    if not isinstance(comps, Mapping) or not isinstance(comps.get(role), Mapping):
        problems.append(f"--{role} {path}: the scenario has no instance '{role}' to replace")
        return
    # abspath, not resolve(): a symlink loop must be reported as such below, not raise RuntimeError
    data["components"] = {**comps, role: {**comps[role], "fmu": os.path.abspath(path)}}
    swapped[role] = f"--{role}"


def _form(
    data: dict[str, Any],
    overrides: Sequence[str],
    base_dir: Path | None,
    fmu_dir: Path | None,
    problems: list[str],
) -> tuple[System | None, bool]:
    """``(system, experiment valid)``: with a bad experiment only, a system with a stand-in experiment,
    so that the FMU and wiring checks still run and report their problems too."""
    from .errors import SystemDescriptionError
    from .system import override_data, system_from_dict

    data = override_data(data, overrides, problems)
    placeholders = {} if fmu_dir is None else {"fmus": fmu_dir}
    try:
        return system_from_dict(data, base_dir=base_dir, placeholders=placeholders), True
    except SystemDescriptionError as exc:
        problems.extend(exc.problems)
    stand_in = {**data, "experiment": {"stop": 1.0, "step": 1.0}}
    try:
        return system_from_dict(stand_in, base_dir=base_dir, placeholders=placeholders), False
    except SystemDescriptionError:
        return None, False


def _repeated_overrides(overrides: Sequence[str]) -> list[str]:
    """One line per name given more than once: which value would win is no choice to make silently."""
    given: dict[str, list[str]] = {}
    for item in overrides:
        target, eq, _ = item.partition("=")
        if eq:
            given.setdefault(target.strip(), []).append(item.strip())
    return [
        f"override {name!r} is given {'twice' if len(items) == 2 else f'{len(items)} times'} "
        f"({', '.join(items)}): give it once"
        for name, items in given.items()
        if len(items) > 1
    ]


def _names_no_instance(item: str) -> bool:
    target, eq, _ = item.partition("=")
    return bool(eq and target.strip()) and "." not in target


def _bare_override(item: str, system: System | None) -> Problem:
    """The problem of an override without its instance (``m1=2``), pointing to the instances whose
    FMUs have a parameter of that name (``plant.m1=2``), when the FMUs can be read already."""
    from .errors import FMULoadError
    from .interface import fmu_interface

    name, _, raw = item.partition("=")
    name, raw = name.strip(), raw.strip()
    owners, known = [], []
    for comp in system.components if system is not None else ():
        try:
            interface = fmu_interface(comp.fmu) if comp.fmu is not None else None
        except FMULoadError:  # reported by the file check
            interface = None
        if interface is None:
            continue
        back = {fmu_name: contract for contract, fmu_name in comp.rename.items()}
        params = [
            back.get(v.name, v.name) for v in interface.variables.values() if v.causality == "parameter"
        ]
        known += [f"{comp.name}.{p}" for p in params]
        if name in params:
            owners.append(f"{comp.name}.{name}={raw}")
    if owners:
        hint = f"did you mean {' or '.join(repr(o) for o in owners)}?"
        return Problem("scenario", "", f"override {item!r} names no instance: {hint}")
    close = difflib.get_close_matches(name, [k.partition(".")[2] for k in known], n=3)
    near = [k for k in known if k.partition(".")[2] in close][:3]
    hint = f" (did you mean {', '.join(repr(k) for k in near)}?)" if near else ""
    return Problem("scenario", "", f"override {item!r} must look like 'instance.name=value'{hint}")


# ------------------------------------------------------------------------------- 2. the FMU files
def _file_problem(path: Path, *, folder_ok: bool = False, limit: int | None = None) -> str | None:
    """Why ``path`` is not a readable regular file of at most ``limit`` bytes (None: it is)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "no such file"
    except OSError as exc:  # e.g. ELOOP: a symlink loop
        return exc.strerror or str(exc)
    except ValueError as exc:  # e.g. a NUL byte in the path
        return str(exc)
    if stat.S_ISDIR(st.st_mode):
        return None if folder_ok else "is a folder, not a file"
    if not stat.S_ISREG(st.st_mode):  # a FIFO or a device would block or never end
        return "is not a regular file (a pipe, socket or device)"
    if not os.access(path, os.R_OK):
        return "cannot be read (permission denied)"
    if limit is not None and st.st_size > limit:
        return f"has {st.st_size} bytes, more than the limit of {limit}"
    return None


def check_fmu_file(path: Path, validation: list[str] | None = None) -> tuple[list[str], str | None]:
    """:func:`fmu_file_problems` with each problem as its line."""
    problems, binary = fmu_file_problems(path, validation)
    return [str(p) for p in problems], binary


def fmu_file_problems(
    path: Path, validation: list[str] | None = None, limits: ArchiveLimits | None = None
) -> tuple[list[Problem], str | None]:
    """The problems of one FMU file without loading it, and the archive name of its binary.

    Parameters
    ----------
    path
        The ``.fmu`` file (known to exist).
    validation
        Filled with what ``fmpy.validation.validate_fmu`` reports, for the contract check.
    limits
        What the archive must keep (:func:`orchestrator.archive.directory_problem`: the number of
        members, safe member names, the sizes); default :class:`~orchestrator.archive.ArchiveLimits`.

    Returns
    -------
    tuple
        ``(problems, binary)``: problems of kind ``file``, ``version``, ``validation`` or ``binary``
        (their lines without the file name), and ``binaries/<platform>/<modelIdentifier><ext>`` when the
        file is fit to be loaded.
    """
    from .errors import FMULoadError
    from .interface import fmpy_description, fmu_interface

    def file(message: str) -> tuple[list[Problem], None]:
        return [Problem("file", "", message)], None

    try:
        with zipfile.ZipFile(path) as zf:
            # checked from the zip directory: a zip bomb is not unpacked, not even by testzip
            refused = directory_problem(zf.infolist(), limits)
            if refused is not None:
                return file(refused)
            bad = zf.testzip()
            names = set(zf.namelist())
    except zipfile.BadZipFile:
        return file("not an FMU: not a zip archive")
    except (OSError, EOFError, ValueError, RuntimeError, NotImplementedError, zipfile.LargeZipFile) as exc:
        return file(f"not an FMU: a corrupt zip archive ({_one_line(str(exc))})")
    except Exception as exc:  # zlib.error and other decoder errors of a damaged member
        return file(f"not an FMU: a corrupt zip archive ({type(exc).__name__}: {_one_line(str(exc))})")
    if bad is not None:
        return file(f"not an FMU: member {bad!r} of the zip archive is corrupt (CRC check failed)")
    if "modelDescription.xml" not in names:
        return file("not an FMU: the zip archive has no modelDescription.xml")
    try:  # the version first: fmpy's reading of an FMI 1.0 description can fail with Python internals
        declared: Any = fmu_interface(path)
    except FMULoadError as exc:
        declared = exc  # fmpy's reading below says what is wrong
    if not isinstance(declared, Exception) and declared.fmi_version not in _RUN_VERSIONS:
        return version_problem(declared.fmi_version, declared.kinds)
    try:  # what fmpy cannot read it cannot validate: its own message says why
        md = fmpy_description(path)
    except Exception as exc:  # fmpy raises plain Exception, lxml XMLSyntaxError, KeyError ...
        return file(f"modelDescription.xml cannot be read: {_one_line(str(exc)) or type(exc).__name__}")
    if isinstance(declared, Exception):  # fmpy's reader accepts what ours does not
        return file(f"modelDescription.xml cannot be read: {_one_line(str(declared))}")
    if declared.co_simulation is None and declared.model_exchange is None:
        return version_problem(declared.fmi_version, declared.kinds)
    try:
        found = [_one_line(str(p)) for p in validate_fmu(path, md)]
    except Exception as exc:  # fmpy's validation of a malformed description
        found = [f"cannot be validated: {_one_line(str(exc))}"]
    problems = [Problem("validation", "fmpy validation", p) for p in found]
    if validation is not None:
        validation.extend(found)
    kind = declared.co_simulation or declared.model_exchange
    binary = binary_member(kind.model_identifier, declared.fmi3)
    if binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") > 1})
        has = f"it has binaries for {', '.join(platforms)}" if platforms else "it has no binaries"
        problems.append(Problem("binary", "", f"has no binary for this platform ({binary}); {has}"))
        return problems, None
    return problems, None if problems else binary


def binary_member(model_identifier: str, fmi3: bool = False) -> str:
    """The archive name of an FMU's binary for this platform: ``binaries/<platform>/<id><extension>``
    (FMI 3.0: the platform tuple, ``x86_64-linux``; FMI 2.0: ``linux64`` ...)."""
    import fmpy

    platform = fmpy.platform_tuple if fmi3 else fmpy.platform
    return f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}"


def version_problem(version: str, kinds: Sequence[str]) -> tuple[list[Problem], None]:
    """The problem of an FMU that is neither FMI 2.0 nor FMI 3.0 with co-simulation or model exchange
    (``kinds``: the interfaces it has)."""
    return [
        Problem(
            "version",
            "",
            f"is an FMI {version} FMU ({' and '.join(kinds) or 'no interface'}); "
            "this master runs FMI 2.0 and FMI 3.0 co-simulation and model-exchange FMUs",
        )
    ], None


#: a variable name that the FMI 2.0 "structured" naming grammar accepts (a subset of it: dotted
#: identifiers of ASCII letters, digits and "_", no array indices, no quoted names, no der(...))
_PLAIN_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")


def validate_fmu(path: Path, md: Any = None) -> list[str]:
    """What ``fmpy.validation.validate_fmu(path)`` reports, the same list, in less time.

    fmpy checks every variable name of a "structured" FMU with an Earley parser (lark), most of the
    time of its validation. A name of the form :data:`_PLAIN_NAME` is accepted by that grammar, so
    when every name has this form, the names' check is left out and everything else is validated as
    fmpy does; otherwise fmpy's own ``validate_fmu`` runs.

    Parameters
    ----------
    path
        The FMU file.
    md
        Anything with fmpy's ``modelVariables`` (their names are checked); None: the names that
        :func:`orchestrator.interface.fmu_interface` reads.
    """
    from fmpy.model_description import ValidationError
    from fmpy.validation import validate_fmu as fmpy_validate_fmu

    from .interface import fmpy_description, fmu_interface

    names = fmu_interface(path).variables if md is None else [v.name for v in md.modelVariables]
    if not all(_PLAIN_NAME.fullmatch(name) for name in names):
        return list(fmpy_validate_fmu(str(path)))

    problems: list[str] = []
    with zipfile.ZipFile(path) as zf:  # fmpy's check of the archive's file paths
        problems += [
            f'The file path "{f.orig_filename}" contains a backslash.'
            for f in zf.filelist
            if "\\" in f.orig_filename
        ]
    try:  # fmpy's validate_fmu, without the variable names' check (validate_variable_names=False)
        fmpy_description(path, validate=True, validate_variable_names=False, validate_model_structure=True)
    except ValidationError as exc:
        problems = exc.problems
    except Exception as exc:  # as fmpy's validate_fmu: the error is the problem
        problems = [str(exc)]
    return problems


def required_functions(declared: FMUInterface) -> tuple[str, ...]:
    """The FMI functions the binary of an FMU with this description must export for the master: those
    of co-simulation, or of model exchange for an FMU that has only that, of its FMI version."""
    if declared.fmi3:
        return _FMI3_CS_FUNCTIONS if declared.co_simulation is not None else _FMI3_ME_FUNCTIONS
    return _FMI2_CS_FUNCTIONS if declared.co_simulation is not None else _FMI2_ME_FUNCTIONS


def _check_files(items: Sequence[tuple[str, Path]], memo: MutableMapping[Any, Any]) -> list[Problem]:
    """Problems of each FMU file (see :func:`fmu_file_problems`), then its binary loaded in a child; each
    named ``"<label> <path>"``."""
    from .interface import fmu_interface

    problems: list[Problem] = []
    children: list[tuple[str, Path, str, subprocess.Popen[str], str]] = []
    try:
        for label, path in items:
            key = ("file", str(path))
            if key in memo:
                problems += [p.within(f"{label} {path}") for p in memo[key]]
                continue
            validation: list[str] = []
            found, binary = fmu_file_problems(path, validation)
            memo[("validation", str(path))] = validation
            memo[key] = found
            problems += [p.within(f"{label} {path}") for p in found]
            if binary is not None:
                # one child per FMU, all at once: a crash or hang names its FMU
                folder = tempfile.mkdtemp(prefix="softarm_preflight_")
                child = subprocess.Popen(
                    load_command(path, binary, Path(folder), required_functions(fmu_interface(path))),
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    errors="replace",
                )
                children.append((label, path, binary, child, folder))
        for label, path, binary, child, _ in children:
            try:
                out, _ = child.communicate(timeout=LOAD_TIMEOUT)
            except subprocess.TimeoutExpired:
                child.kill()
                child.communicate()
                why: str | None = f"loading it did not finish within {LOAD_TIMEOUT:g} s"
            else:
                why = load_failure(child.returncode, out)
            if why is not None:
                problem = Problem("binary", f"its binary {binary} cannot be loaded", why)
                memo[("file", str(path))] = [*memo[("file", str(path))], problem]
                problems.append(problem.within(f"{label} {path}"))
    finally:  # also on Ctrl-C: no child outlives the check, no folder is left behind
        for *_, child, folder in children:
            if child.poll() is None:
                child.kill()
                child.wait()
            shutil.rmtree(folder, ignore_errors=True)
    return problems


def load_command(
    fmu: Path, binary: str, folder: Path, functions: Sequence[str] = _FMI2_CS_FUNCTIONS
) -> list[str]:
    """The command of a child process that loads the binary ``binary`` (its archive name) of ``fmu`` and
    looks up ``functions`` (default: the FMI 2.0 co-simulation ones; :func:`required_functions`):
    unpacked into ``folder`` (made and removed by the caller), or read where it is when ``fmu`` is the
    folder an FMU was unpacked into (:func:`orchestrator.archive.unpack`). Its outcome is
    :func:`load_failure`'s."""
    return [sys.executable, "-I", "-c", _LOAD_SCRIPT, str(folder), str(fmu), binary, *functions]


def load_failure(status: int, output: str) -> str | None:
    """Why the binary did not load, from the exit status and output of :func:`load_command`'s process
    (None: it loaded)."""
    if status == 0:
        return None
    last = [line for line in output.splitlines() if line.strip()]
    if status < 0:
        try:
            name = signal.Signals(-status).name
        except ValueError:
            name = f"signal {-status}"
        return f"the process that loaded it died of {name}"
    return last[-1].strip() if last else f"the process that loaded it exited with status {status}"


# ------------------------------------------------------------------------------- 4. wiring, step, size
def _check_run(
    system: System, where: Callable[[str], str], hooks: Hooks, experiment_ok: bool = True
) -> list[Problem]:
    from .errors import SystemDescriptionError
    from .master import check_size
    from .model_exchange import make_slave
    from .wiring import resolve

    problems: list[Problem] = []
    slaves = {}
    for comp in system.components:
        try:  # reads the model description only; nothing is loaded
            slaves[comp.name] = make_slave(comp, validate=False)
        except SystemDescriptionError as exc:  # the interface asked for is not the FMU's
            problems += problems_of("scenario", exc.problems)
        except Exception as exc:  # checked above; a last guard
            problems.append(Problem("file", f"{where(comp.name)} {comp.fmu}", _one_line(str(exc))))
    if problems:
        return problems
    try:
        wiring = resolve(system, slaves)
    except WiringError as exc:
        return problems_of("wiring", exc.problems)
    for comp in system.components:
        problems += range_problems(comp)
    if not experiment_ok:  # the experiment's own problems are reported already
        return problems
    problems += problems_of("experiment", hooks.system(system, slaves))
    try:
        check_size(system, wiring)
    except SystemDescriptionError as exc:
        problems += problems_of("size", exc.problems)
    return problems


def range_problems(comp: Component) -> list[Problem]:
    """One problem per parameter value of ``comp`` (its scenario's and ``--set``'s) outside the min/max
    that its FMU declares for it, naming the parameter, the value and the range; none for a component
    without an FMU file or a value that is not a number (the wiring check reports those)."""
    from .interface import fmu_interface, number_text, range_text

    if comp.fmu is None:
        return []
    interface = fmu_interface(comp.fmu)
    problems = []
    for name, value in comp.parameters.items():
        var = interface.variables.get(comp.fmu_name(name))
        if var is None or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value):
            continue  # refused as such before
        low, high = interface.declared_range(var)
        if (low is None or value >= low) and (high is None or value <= high):
            continue
        unit = var.unit or interface.declared(var, "unit")
        shown = f" {unit}" if unit and unit != "1" else ""
        problems.append(
            Problem(
                "parameter",
                "",
                f"{comp.name}.{name} = {number_text(value)}{shown} is out of range: it must be "
                f"{range_text(low, high, unit)}",
            )
        )
    return problems


def _one_line(text: str) -> str:
    return " ".join(text.split())
