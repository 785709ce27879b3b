"""The five levels of the battery; each returns its checks (and writes its figures into the report's
staging folder).

The candidate is read once, within the archive limits (:func:`admit`): every level uses the folder it was
unpacked into. It stands in for our component of its role; every behavioural level compares it with ours
under the same inputs, and runs each case and simulation in a child process (:mod:`.fmi_cases`,
:mod:`.sim`) started through the qualification's :class:`.children.Children`.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ...archive import ArchiveLimits
from ...outdir import pause_point
from .checks import FMI_VERSIONS, Check
from .children import Children
from .sim import ClosedLoop, OpenLoop, Outcome, run_in_child
from .stimuli import controller_stimuli, plant_stimuli

__all__ = [
    "Admission",
    "Candidate",
    "admit",
    "closed_loop_level",
    "contract_level",
    "fmi_level",
    "reference_level",
    "robustness_level",
    "runnable_problems",
]

_PLANT_OUTPUTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
_CONTROLLER_OUTPUTS = ("P1a", "P1b", "P2a", "P2b", "q1d", "q2d", "Sd1", "Sd2")
_STEP = 1e-3  # s, the study's communication step and our controller's sample period T
_CONCURRENT = 4  # child processes at once (most of their time is spent starting or waiting)
_P_MAX = 6e5  # Pa, our plant's highest pressure: the scale of a controller's pressure differences


@dataclass(frozen=True)
class Candidate:
    """The component under test and how it is connected.

    Attributes
    ----------
    fmu, role
        The FMU file and ``"plant"`` or ``"controller"``.
    rename
        Contract name -> the FMU's variable name.
    transforms
        Contract name -> ``(factor, offset)`` on the connection at that port (from a scenario).
    parameters
        Parameter values (the FMU's names) from a scenario.
    fmu_dir
        The folder of our FMUs (the other role, and the reference of this one).
    """

    fmu: Path
    role: str
    fmu_dir: Path
    rename: Mapping[str, str] = field(default_factory=dict)
    transforms: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    parameters: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ours(self) -> Path:
        """Our FMU of the same role."""
        return self.fmu_dir / ("SoftArmPlant.fmu" if self.role == "plant" else "SoftArmController.fmu")


def _fmt(x: float) -> str:
    return f"{x:.3g}"


# ------------------------------------------------------------------------------------------ contract
@dataclass(frozen=True)
class Admission:
    """What the one guarded reading of the candidate found, before any level runs (:func:`admit`).

    Attributes
    ----------
    file
        What keeps it from being an FMU the levels run (the archive, its limits and members, its model
        description, its FMI version and kind), one line each: ``contract.file``'s findings.
    validation
        What fmpy's validation reported; None when it did not run (the file stopped before it).
    binary_problems
        Why it has no binary for this platform; None when that was not looked at.
    binary
        The archive name of its binary for this platform, when it has one.
    unpacked
        The folder it was unpacked into, once for every level (None: not unpacked).
    refusal
        Why no level after ``contract`` can run it ("": they can).
    version
        The FMI version it declares ("": unreadable).
    """

    file: tuple[str, ...]
    validation: tuple[str, ...] | None = None
    binary_problems: tuple[str, ...] | None = None
    binary: str | None = None
    unpacked: Path | None = None
    refusal: str = ""
    version: str = ""


def _one_line(text: str) -> str:
    """``text`` with its line breaks and runs of spaces made single spaces (a message in one line)."""
    return re.sub(r"\s+", " ", text).strip()


def admit(path: Path, folder: Path, limits: ArchiveLimits | None = None) -> Admission:
    """Read the candidate once, within ``limits``: its archive and model description (without loading
    anything), its FMI version and kind against :data:`.checks.FMI_VERSIONS`, its binary; then, if the
    levels can run it, unpack it into ``folder`` (:func:`orchestrator.archive.unpack`), the copy every
    level uses."""
    from ...archive import ArchiveError, unpack
    from ...interface import fmu_interface
    from ...preflight import binary_member, fmu_file_problems

    validation: list[str] = []
    try:
        problems, _ = fmu_file_problems(path, validation, limits)
    except OSError as exc:
        why = f"cannot be read: {exc.strerror or exc}"
        return Admission((why,), refusal=f"the file {why}")
    unreadable = [str(p) for p in problems if p.kind == "file"]
    if unreadable:
        why = unreadable[0].removeprefix("not an FMU: ")
        return Admission(tuple(unreadable), refusal=f"the file cannot be an FMU: {why}")
    declared = fmu_interface(path)  # readable: fmu_file_problems read it
    version, kinds = declared.fmi_version, " and ".join(declared.kinds) or "no interface"
    refused = [str(p) for p in problems if p.kind == "version"]
    if version not in FMI_VERSIONS:
        why = f"an FMI {version} FMU ({kinds}): the levels run FMI {' or '.join(FMI_VERSIONS)} FMUs"
        return Admission(tuple(refused) or (why,), refusal=why, version=version)
    if declared.co_simulation is None:
        why = f"an FMI {version} FMU without co-simulation ({kinds}): the levels run co-simulation FMUs"
        return Admission(tuple(refused) or (why,), refusal=why, version=version)
    if refused:  # the master refuses what the levels would run (its own list of versions)
        return Admission(tuple(refused), refusal=refused[0], version=version)
    missing = tuple(str(p) for p in problems if p.kind == "binary")
    found = Admission((), tuple(validation), missing, None, None, "", version)
    if missing:
        return replace(found, refusal=f"no binary for this platform: {missing[0]}")
    binary = binary_member(declared.co_simulation.model_identifier, declared.fmi3)
    try:
        unpacked = unpack(path, folder, limits)
    except ArchiveError as exc:
        why = f"cannot be unpacked: {_one_line(str(exc))}"
        return replace(found, file=(why,), binary=binary, refusal=f"the file {why}")
    return replace(found, binary=binary, unpacked=unpacked)


def runnable_problems(path: Path, timeout: float = 120.0) -> list[str]:
    """Why an FMU cannot run: its file (zip, sizes, a binary for this platform), its binary loaded in a
    child process, and one instance made, initialised and freed in another (an FMU whose Python code
    raises on import fails here). Empty when it can run."""
    from ...archive import ArchiveError, unpack
    from ...preflight import _check_files

    # each problem without its "fmu <path>" label; fmpy's validation is a check of its own
    # (contract.validate, and check_fmu's errors)
    problems = [p.message for p in _check_files([("fmu", path)], {}) if p.kind != "validation"]
    if problems:
        return problems
    with tempfile.TemporaryDirectory(prefix="softarm_check_") as folder:
        try:
            unpacked = unpack(path, Path(folder, "fmu"))
        except ArchiveError as exc:
            return [f"cannot be unpacked: {exc}"]
        result = _fmi_case(unpacked, path, "smoke", {"step": _STEP}, timeout, Children())
    if result["verdict"] != "PASS":
        return [f"an instance cannot be made and initialised: {result['why']}"]
    return []


def _runs(cand: Candidate, admission: Admission, tol: Mapping[str, float], children: Children) -> list[str]:
    """Why the admitted candidate cannot run: its binary loaded in a child process (from the unpacked
    copy), then one instance made, initialised and freed in another."""
    from ...interface import fmu_interface
    from ...preflight import LOAD_TIMEOUT, load_command, load_failure, required_functions

    if admission.unpacked is None or admission.binary is None:
        return [admission.refusal or "the file was not unpacked"]
    functions = required_functions(fmu_interface(cand.fmu))
    command = load_command(admission.unpacked, admission.binary, admission.unpacked, functions)
    loaded = children.run(command, LOAD_TIMEOUT)
    why = (
        f"loading it did not finish within {LOAD_TIMEOUT:g} s"
        if loaded.hung
        else load_failure(loaded.status, loaded.output)
    )
    if why is not None:
        return [f"its binary {admission.binary} cannot be loaded: {why}"]
    result = _fmi_case(admission.unpacked, cand.fmu, "smoke", {"step": _STEP}, tol["fmi_timeout"], children)
    if result["verdict"] != "PASS":
        return [f"an instance cannot be made and initialised: {result['why']}"]
    return []


def contract_level(
    cand: Candidate, tol: Mapping[str, float], admission: Admission, children: Children
) -> list[Check]:
    """``contract``: the file and its binary, fmpy's validation, co-simulation, the role's signals; each
    check says N/A, and why, where what it looks at could not be reached (never a PASS unchecked)."""
    from ..contract import check_fmu

    versions = " or ".join(FMI_VERSIONS)
    checks = [
        Check(
            "contract.file",
            "contract",
            "FAIL" if admission.file else "PASS",
            f"{len(admission.file)} problem(s)",
            f"a zip within the unpacking limits (members, their sizes, no absolute, '..' or symbolic-link "
            f"member) with a readable FMI {versions} co-simulation modelDescription.xml",
            "; ".join(admission.file) or f"readable FMI {admission.version} co-simulation FMU",
        )
    ]
    before = admission.refusal or "the file stopped before"
    validation = admission.validation
    if validation is None:
        checks.append(Check("contract.validate", "contract", "N/A", why=f"not validated: {before}"))
    else:
        checks.append(
            Check(
                "contract.validate",
                "contract",
                "FAIL" if validation else "PASS",
                f"{len(validation)} problem(s)",
                "fmpy.validation.validate_fmu reports nothing",
                "; ".join(validation) or "fmpy's validation passes",
            )
        )
    missing = admission.binary_problems
    if missing is None:
        checks.append(Check("contract.binary", "contract", "N/A", why=f"not looked for: {before}"))
    else:
        checks.append(
            Check(
                "contract.binary",
                "contract",
                "FAIL" if missing else "PASS",
                "",
                "a binary for this platform",
                "; ".join(missing) or f"{admission.binary} present",
            )
        )
    if admission.refusal:
        checks.append(Check("contract.runs", "contract", "N/A", why=admission.refusal))
    else:
        runnable = _runs(cand, admission, tol, children)
        checks.append(
            Check(
                "contract.runs",
                "contract",
                "FAIL" if runnable else "PASS",
                "",
                "binary loads, exports the FMI co-simulation functions, an instance initialises",
                "; ".join(runnable) or "loaded, instantiated, initialised and freed",
            )
        )
    if not admission.version or admission.version not in FMI_VERSIONS:
        why = admission.refusal or "the model description is unreadable"
        checks.append(Check("contract.signals", "contract", "N/A", why=why))
        return checks
    report = check_fmu(cand.fmu, cand.role, dict(cand.rename) or None, validation=list(validation or ()))
    errors = [str(e) for e in report.of_level("error", besides=("validation", "version"))]
    checks.append(
        Check(
            "contract.signals",
            "contract",
            "FAIL" if errors else "PASS",
            f"{len(errors)} error(s), {len(report.warnings)} warning(s)",
            f"the {cand.role} contract's names, causalities, types, variabilities and units",
            "; ".join(errors) or "; ".join([*report.warnings, *report.notes][:3]) or "every signal matches",
        )
    )
    return checks


# ------------------------------------------------------------------------------------------------ fmi
_SIGNALS = {s.value: s.name for s in signal.Signals}


def _fmi3(path: Path) -> bool:
    """An FMI 3.0 FMU (its cases are :mod:`.fmi3_cases`); False for an unreadable file."""
    from ...errors import FMULoadError
    from ...interface import fmu_interface

    try:
        return fmu_interface(path).fmi3
    except FMULoadError:
        return False


def _fmi_case(
    unpacked: Path, path: Path, case: str, config: Mapping[str, Any], timeout: float, children: Children
) -> dict[str, Any]:
    """Play one case of :mod:`.fmi_cases` (FMI 2.0) or :mod:`.fmi3_cases` (FMI 3.0) on the FMU ``path``
    unpacked in ``unpacked``, in a child process; a death names the signal and the call."""
    module = "fmi3_cases" if _fmi3(path) else "fmi_cases"
    command = [
        sys.executable,
        "-m",
        f"softarm.orchestrator.study.qualify.{module}",
        case,
        str(path),
        json.dumps({**config, "unpacked": str(unpacked)}),
    ]
    done = children.run(command, timeout)
    lines = [line for line in done.output.splitlines() if line.strip()]
    calls = [line[5:] for line in lines if line.startswith("call ")]
    during = f" during {calls[-1]}" if calls else ""
    tail = [line for line in lines if not line.startswith("call ")][-20:]
    if done.hung:
        return {
            "verdict": "FAIL",
            "value": "time-out",
            "log": tail,
            "why": f"no answer within {timeout:g} s{during} (time-out; the process was killed)",
        }
    if done.status < 0:
        name = _SIGNALS.get(-done.status, f"signal {-done.status}")
        return {
            "verdict": "FAIL",
            "value": name,
            "log": tail,
            "why": f"the host process died of {name}{during}",
        }
    try:
        return json.loads(lines[-1])
    except (IndexError, ValueError):
        return {
            "verdict": "FAIL",
            "value": f"exit {done.status}",
            "log": tail,
            "why": f"the host process ended with status {done.status}{during}: "
            f"{tail[-1] if tail else 'no output'}",
        }


_FMI_CASES = (
    "instantiate-free",
    "lifecycle",
    "reset",
    "out-of-order",
    "unknown-vr",
    "wrong-type",
    "fixed-after-init",
    "nan-input",
    "fmu-state",
)


def fmi_level(
    cand: Candidate, tol: Mapping[str, float], admission: Admission, children: Children
) -> list[Check]:
    """``fmi``: each case in its own process; then two runs compared bit for bit (determinism)."""
    if admission.unpacked is None:
        return [Check("fmi.run", "fmi", "N/A", why=admission.refusal or "the file was not unpacked")]
    config = {"step": _STEP, "steps": 20}
    checks = []
    fmi3 = _fmi3(cand.fmu)
    cases, expected = (_FMI3_CASES, _FMI3_EXPECTED) if fmi3 else (_FMI_CASES, _FMI_EXPECTED)
    # the cases are independent processes: a few at once, so that hung ones wait their time-outs together
    jobs = [(case, config) for case in cases] + [("trace", {**config, "steps": 50})] * 2
    unpacked, timeout = admission.unpacked, tol["fmi_timeout"]
    answers = children.map(
        lambda job: _fmi_case(unpacked, cand.fmu, *job, timeout, children), jobs, _CONCURRENT
    )
    for case, r in zip(cases, answers, strict=False):
        checks.append(
            Check(
                f"fmi.{case}",
                "fmi",
                r["verdict"],
                r.get("value", ""),
                expected[case],
                r.get("why", ""),
                log=tuple(r.get("log", ())),
            )
        )
    runs = answers[len(cases) :]
    if any(r["verdict"] != "PASS" for r in runs):
        bad = next(r for r in runs if r["verdict"] != "PASS")
        checks.append(
            Check(
                "fmi.determinism",
                "fmi",
                "FAIL",
                bad.get("value", ""),
                _FMI_EXPECTED["trace"],
                f"a run did not complete: {bad.get('why', '')}",
                log=tuple(bad.get("log", ())),
            )
        )
    else:
        same = runs[0]["value"] == runs[1]["value"]
        checks.append(
            Check(
                "fmi.determinism",
                "fmi",
                "PASS" if same else "FAIL",
                f"sha256 {runs[0]['value']} / {runs[1]['value']}",
                _FMI_EXPECTED["trace"],
                "two runs in two processes give the same outputs bit for bit"
                if same
                else "two runs of the same inputs give different outputs",
            )
        )
    return checks


_FMI_EXPECTED = {
    "instantiate-free": "3 instantiate/free cycles and 2 instances at once, no crash",
    "lifecycle": "setup, init, 20 steps, terminate, free: fmi2OK, finite outputs",
    "reset": "fmi2Reset then a second run: identical outputs",
    "out-of-order": "no crash; the answer is the FMU's choice (reported)",
    "unknown-vr": "get/set of a value reference the FMU lacks: fmi2Error",
    "wrong-type": "fmi2GetInteger/Boolean of a Real: fmi2Error",
    "fixed-after-init": "set a fixed parameter after initialisation: fmi2Error",
    "nan-input": "refused, or finite outputs (the FMU's choice)",
    "fmu-state": "get/set (and serialize) round trips repeat the run bit for bit",
    "trace": "two runs of 50 steps: bit-identical outputs",
}
#: the cases of an FMI 3.0 FMU (:mod:`.fmi3_cases`): FMI 2.0's in FMI 3.0 terms, Step Mode's host
#: errors, and Event Mode at the clocks' activations against plain co-simulation
_FMI3_CASES = (
    "instantiate-free",
    "lifecycle",
    "reset",
    "out-of-order",
    "step-mode",
    "unknown-vr",
    "wrong-type",
    "fixed-after-init",
    "nan-input",
    "fmu-state",
    "event-mode",
)
_FMI3_EXPECTED = {
    "instantiate-free": "3 instantiate/free cycles and 2 instances at once, no crash",
    "lifecycle": "instantiate, init, 20 steps (Event Mode at each clock activation), terminate, free: "
    "fmi3OK, finite outputs",
    "reset": "fmi3Reset then a second run: identical outputs",
    "out-of-order": "no crash; the answer is the FMU's choice (reported)",
    "step-mode": "Event Mode calls and clocked reads in Step Mode: no crash; the FMU's choice (reported)",
    "unknown-vr": "get/set of a value reference the FMU lacks: fmi3Error",
    "wrong-type": "fmi3GetInt32/Boolean/Float32 of a Float64: fmi3Error",
    "fixed-after-init": "set a fixed parameter after initialisation: fmi3Error",
    "nan-input": "refused, or finite outputs (the FMU's choice)",
    "fmu-state": "get/set (and serialize) round trips repeat the run bit for bit",
    "event-mode": "clocks activated in Event Mode; without Event Mode (if accepted) the same outputs",
    "trace": "two runs of 50 steps: bit-identical outputs",
}


# ------------------------------------------------------------------------------------------ reference
def _open(runner: Runner, cand: Candidate, ours: bool, stimulus: Any, outputs: tuple[str, ...]) -> Outcome:
    if ours:  # ours as the default study sets it up (e.g. the plant starting on the reference trajectory)
        study = _ours(cand, "default").component(cand.role).parameters
        return runner.open(OpenLoop(cand.role, cand.ours, stimulus, outputs, {}, {}, dict(study)), ours=True)
    # the candidate set up as the default study sets up ours, where it has the same parameters
    placed, _ = _without_missing_parameters(cand, place(cand, "default"))
    job = OpenLoop(cand.role, cand.fmu, stimulus, outputs, dict(cand.rename), dict(cand.transforms),
                   dict(placed.component(cand.role).parameters))  # fmt: skip
    return runner.open(job)


def _difference(
    name: str, a: np.ndarray, b: np.ndarray, tol: Mapping[str, float]
) -> tuple[float, float, str]:
    """``(measure, threshold, text)`` of the largest difference of an output, in its tolerance's terms."""
    d = np.abs(a - b)
    if name.startswith("S") and name[1:].isdigit():
        scale = max(float(np.max(np.abs(b))), 1e-12)
        return float(np.max(d)) / scale, tol["S_rel"], "relative to max|S_ours|"
    if name.startswith("P"):
        return float(np.max(d)) / _P_MAX, tol["P_rel"], "relative to P_max = 6 bar"
    key = {
        "q1": "q_abs",
        "q2": "q_abs",
        "q1dot": "qdot_abs",
        "q2dot": "qdot_abs",
        "tau1": "tau_abs",
        "tau2": "tau_abs",
    }.get(name, "ref_abs")
    return float(np.max(d)), tol[key], "absolute"


def reference_level(
    cand: Candidate, tol: Mapping[str, float], report_dir: Path, runner: Runner
) -> list[Check]:
    """``reference``: open loop beside our component under fixed stimuli, sample by sample."""
    from .figures import comparison_figure

    if cand.role == "plant":
        stimuli, outputs = plant_stimuli(), _PLANT_OUTPUTS
    else:
        ours_plant = replace(cand, role="plant", fmu=cand.fmu_dir / "SoftArmPlant.fmu")
        recorded = {}
        for stim in plant_stimuli():
            if stim.name in ("step", "sweep"):
                run = _open(runner, ours_plant, True, stim, ("q1", "q2", "q1dot", "q2dot", "S1", "S2"))
                recorded[stim.name] = (run.columns, run.data)
        stimuli, outputs = controller_stimuli(recorded, _STEP), _CONTROLLER_OUTPUTS
    jobs = [(stim, ours) for stim in stimuli for ours in (True, False)]
    done = runner.children.map(lambda job: _open(runner, cand, job[1], job[0], outputs), jobs, _CONCURRENT)
    checks: list[Check] = []
    for n, stim in enumerate(stimuli):
        mine, theirs = done[2 * n], done[2 * n + 1]
        prefix = f"reference.{stim.name}"
        if mine.error:
            checks.append(
                Check(f"{prefix}.run", "reference", "N/A", why=f"our component stopped: {mine.error}")
            )
            continue
        if stim.name == "pulse" and not any(n.startswith("tau_ext") for n in _inputs_of(cand)):
            checks.append(
                Check(
                    f"{prefix}.run",
                    "reference",
                    "N/A",
                    why="the candidate has no external torque inputs tau_ext1/tau_ext2",
                )
            )
            continue
        if theirs.error:
            checks.append(
                Check(
                    f"{prefix}.run",
                    "reference",
                    "FAIL",
                    "stopped",
                    "runs to the end",
                    f"{stim.description}: {theirs.error}",
                    log=theirs.messages,
                )
            )
            continue
        figure = f"reference_{stim.name}.png"
        shown = [n for n in outputs if n in theirs.present and n in mine.present]
        comparison_figure(
            report_dir / figure, mine, theirs, shown, f"{cand.role} reference: {stim.description}"
        )
        pause_point(f"write:{figure}")  # test hook: a figure of the report being staged is written
        for name in outputs:
            cid = f"{prefix}.{name}"
            if name not in theirs.present:
                checks.append(Check(cid, "reference", "N/A", why=f"the candidate has no output {name}"))
                continue
            n = min(len(mine.data), len(theirs.data))
            a, b = theirs.column(name)[:n], mine.column(name)[:n]
            measure, threshold, how = _difference(name, a, b, tol)
            k = int(np.argmax(np.abs(a - b)))
            ok = measure <= threshold
            why = (
                f"{name} matches ours under '{stim.name}'"
                if ok
                else f"{name} departs from ours under '{stim.name}' ({stim.description}); largest at "
                f"t = {mine.column('time')[k]:.3f} s: {a[k]:.6g} vs {b[k]:.6g}"
            )
            checks.append(
                Check(
                    cid,
                    "reference",
                    "PASS" if ok else "FAIL",
                    f"{_fmt(measure)} ({how})",
                    f"<= {threshold:g}",
                    why,
                    (figure,),
                )
            )
    return checks


def _inputs_of(cand: Candidate) -> set[str]:
    """Contract names of the candidate's inputs."""
    from ...loader import fmu_slave
    from ..contract import CONTRACTS

    variables = fmu_slave(cand.fmu, "dut", validate=False).variables
    return {
        s.name
        for s in CONTRACTS[cand.role]
        if s.causality == "input" and cand.rename.get(s.name, s.name) in variables
    }


# ---------------------------------------------------------------------------------------- closed loop
class Runner:
    """Closed-loop simulations in child processes, each run once per qualification; the runs with our
    own components only are also kept in ``cache`` (a folder), keyed by the FMU files and the system, so
    that a second qualification does not repeat them.

    Parameters
    ----------
    timeout
        Seconds one simulation may take [s].
    children
        The qualification's child processes (killed together on Ctrl-C).
    cache
        Folder for our runs' outcomes, or None to keep nothing on disk.
    unpacked
        FMU file -> the folder it was unpacked into once for the qualification (the candidate): every
        simulation of that FMU uses the folder.
    """

    def __init__(
        self,
        timeout: float,
        children: Children,
        cache: Path | None = None,
        unpacked: Mapping[Path, Path] | None = None,
    ) -> None:
        self.timeout, self.children, self.cache = timeout, children, cache
        self.unpacked = dict(unpacked or {})
        self._seen: dict[bytes, Outcome] = {}

    def run(self, system: Any, rate: float = 1.0, *, ours: bool = False) -> Outcome:
        """A closed-loop run of ``system`` with the plant at ``rate`` times the communication step."""
        import pickle

        key = pickle.dumps((system, rate))
        return self._job(ClosedLoop(system, plant_rate=rate), key, ours, [c.fmu for c in system.components])

    def open(self, job: OpenLoop, *, ours: bool = False) -> Outcome:
        """An open-loop run (kept like a closed-loop one when it is ours)."""
        import pickle

        return self._job(job, pickle.dumps(job), ours, [job.fmu])

    def _job(self, job: OpenLoop | ClosedLoop, key: bytes, ours: bool, fmus: list[Any]) -> Outcome:
        import hashlib
        import pickle

        if key in self._seen:
            return self._seen[key]
        file = None
        if ours and self.cache is not None:
            digest = hashlib.sha256(key)
            for fmu in fmus:
                if fmu is not None:
                    digest.update(Path(fmu).read_bytes())
            file = self.cache / f"{digest.hexdigest()[:32]}.pickle"
            if file.is_file():
                try:
                    self._seen[key] = pickle.loads(file.read_bytes())
                    return self._seen[key]
                except Exception:  # a damaged cache file: run again and replace it
                    file.unlink(missing_ok=True)
        outcome = run_in_child(self._with_unpacked(job), self.timeout, self.children)
        self._seen[key] = outcome
        if file is not None and not outcome.error:
            file.parent.mkdir(parents=True, exist_ok=True)
            partial = file.with_suffix(f".{os.getpid()}.tmp")
            partial.write_bytes(pickle.dumps(outcome))
            partial.replace(file)  # whole or absent, also with two qualifications at once
        return outcome

    def _with_unpacked(self, job: OpenLoop | ClosedLoop) -> OpenLoop | ClosedLoop:
        """``job`` reading each FMU of :attr:`unpacked` from its folder (after the job's key is taken:
        the folder changes from one qualification to the next, the run does not)."""
        if isinstance(job, OpenLoop):
            return replace(job, unpacked=self.unpacked.get(Path(job.fmu)))
        found = {
            c.name: self.unpacked[Path(c.fmu)]
            for c in job.system.components
            if c.fmu is not None and Path(c.fmu) in self.unpacked
        }
        return replace(job, unpacked=found)


def place(cand: Candidate, scenario: str, overrides: tuple[str, ...] = ()) -> Any:
    """A shipped scenario with the candidate in its role: its FMU, renames, parameters and the
    transformations of its connections; ``overrides`` (``instance.param=value``) applied last."""
    from ...system import apply_overrides
    from ..runs import load_scenario

    system, _ = load_scenario(scenario, cand.fmu_dir)
    system = apply_overrides(system, overrides)
    comp = system.component(cand.role)
    params = {**comp.parameters, **cand.parameters}
    new = replace(comp, fmu=cand.fmu, rename=dict(cand.rename), parameters=params)
    conns = []
    for c in system.connections:
        port = c.target_var if c.target == cand.role else c.source_var if c.source == cand.role else None
        if port is not None and port in cand.transforms:
            factor, offset = cand.transforms[port]
            c = replace(c, factor=factor, offset=offset)
        conns.append(c)
    return replace(
        system, components=tuple(new if x is comp else x for x in system.components), connections=tuple(conns)
    )


def _ours(cand: Candidate, scenario: str, overrides: tuple[str, ...] = ()) -> Any:
    from ...system import apply_overrides
    from ..runs import load_scenario

    system, _ = load_scenario(scenario, cand.fmu_dir)
    return apply_overrides(system, overrides)


def _without_missing_parameters(cand: Candidate, system: Any) -> tuple[Any, list[str]]:
    """Drop parameters the candidate does not have; return the system and the names dropped."""
    from ...loader import fmu_slave

    variables = fmu_slave(cand.fmu, "dut", validate=False).variables
    comp = system.component(cand.role)
    kept = {k: v for k, v in comp.parameters.items() if k in variables}
    dropped = sorted(set(comp.parameters) - set(kept))
    new = replace(comp, parameters=kept)
    return replace(system, components=tuple(new if x is comp else x for x in system.components)), dropped


def _distance(run: Outcome, ref: Outcome) -> tuple[float, float]:
    """Largest |q - q_ours| over both joints [rad] and its time [s] (exchange tables)."""
    n = min(len(run.exchange), len(ref.exchange))
    d = np.abs(run.exchange[:n, 1:3] - ref.exchange[:n, 1:3])
    k = int(np.argmax(np.max(d, axis=1)))
    return float(np.max(d)), float(ref.exchange[k, 0])


def closed_loop_level(
    cand: Candidate,
    tol: Mapping[str, float],
    report_dir: Path,
    runner: Runner,
) -> list[Check]:
    """``closed-loop``: the default study (AC1-AC10 with run B), the constant-stiffness run and the
    disturbance study, each beside the same run with our component."""
    from ..acceptance import run_checks
    from ..runs import controller_parameters
    from .figures import closed_loop_figure

    checks: list[Check] = []
    outcomes: dict[str, tuple[Outcome | None, Outcome]] = {}
    for scenario in ("default", "constant-stiffness", "disturbance"):
        cid = f"closed-loop.{scenario}"
        system, dropped = _without_missing_parameters(cand, place(cand, scenario))
        if (
            scenario == "disturbance"
            and cand.role == "plant"
            and not {"tau_ext1", "tau_ext2"} & _inputs_of(cand)
        ):
            checks.append(
                Check(
                    f"{cid}.run",
                    "closed-loop",
                    "N/A",
                    why="the plant has no external torque inputs: the disturbance study needs them",
                )
            )
            continue
        if dropped and scenario != "default":
            checks.append(
                Check(
                    f"{cid}.run",
                    "closed-loop",
                    "N/A",
                    why=f"the candidate lacks the parameter(s) {', '.join(dropped)} this run sets",
                )
            )
            continue
        theirs, mine = runner.run(system), runner.run(_ours(cand, scenario), ours=True)
        outcomes[scenario] = (theirs, mine)
        if theirs.error:
            checks.append(
                Check(
                    f"{cid}.run",
                    "closed-loop",
                    "FAIL",
                    "stopped",
                    "runs to the end",
                    theirs.error,
                    log=theirs.messages,
                )
            )
            continue
        checks.append(
            Check(
                f"{cid}.run",
                "closed-loop",
                "PASS",
                "completed",
                "runs to the end",
                f"{len(theirs.data)} rows",
            )
        )
        dist, at = _distance(theirs, mine)
        figure = f"closed_loop_{scenario}.png"
        closed_loop_figure(report_dir / figure, theirs, mine, f"closed loop, {scenario}: candidate and ours")
        pause_point(f"write:{figure}")
        checks.append(
            Check(
                f"{cid}.distance",
                "closed-loop",
                "PASS" if dist <= tol["closed_q_abs"] else "FAIL",
                f"{_fmt(dist)} rad at t = {at:.3f} s",
                f"<= {tol['closed_q_abs']:g} rad",
                "largest |q - q_ours| over both joints",
                (figure,),
            )
        )
    theirs_a = outcomes.get("default", (None, None))[0]
    if theirs_a is not None and not theirs_a.error:
        theirs_b = outcomes.get("constant-stiffness", (None, None))[0]
        run_b = theirs_b.exchange if theirs_b is not None and not theirs_b.error else None
        params = controller_parameters(_ours(cand, "default"))
        for r in run_checks(theirs_a.exchange, run_b, params):
            values = ", ".join(f"{v:.4g}" for v in r.values)
            na = r.id == "AC7" and run_b is None
            checks.append(
                Check(
                    f"closed-loop.default.{r.id}",
                    "closed-loop",
                    "N/A" if na else r.verdict,
                    f"{values} {r.unit}".strip(),
                    r.threshold,
                    "needs the constant-stiffness run"
                    if na
                    else r.not_applicable or f"{r.description}; {r.detail}".strip("; "),
                )
            )
    else:
        for j in range(1, 11):
            checks.append(
                Check(
                    f"closed-loop.default.AC{j}",
                    "closed-loop",
                    "N/A",
                    why="the default study did not run to the end",
                )
            )
    return checks


# ----------------------------------------------------------------------------------------- robustness
def robustness_level(
    cand: Candidate, tol: Mapping[str, float], report_dir: Path, runner: Runner
) -> list[Check]:
    """``robustness``: the plant's communication step halved and doubled, the controller's sample period
    kept (the plant sub-steps, or steps every second sample holding its outputs). The deviation from the
    candidate's nominal run has a band; the acceptance checks must hold wherever ours hold under the
    same change (a slower plant rate costs our own loop some accuracy too)."""
    from ..acceptance import run_checks
    from ..runs import controller_parameters

    system, _ = _without_missing_parameters(cand, place(cand, "default"))
    nominal = runner.run(system)
    checks: list[Check] = []
    params = controller_parameters(_ours(cand, "default"))
    for label, ratio in (("half", 0.5), ("double", 2.0)):
        cid = f"robustness.{label}"
        what = f"plant step {ratio * _STEP * 1e3:g} ms, controller sample period 1 ms kept"
        if nominal.error:
            for name in ("deviation", "acceptance"):
                checks.append(
                    Check(f"{cid}.{name}", "robustness", "N/A", why="the nominal run did not finish")
                )
            continue
        out = runner.run(system, ratio)
        if out.error:
            checks.append(
                Check(
                    f"{cid}.deviation",
                    "robustness",
                    "FAIL",
                    "stopped",
                    "runs to the end",
                    f"{what}: {out.error}",
                    log=out.messages,
                )
            )
            checks.append(Check(f"{cid}.acceptance", "robustness", "N/A", why="the run did not finish"))
            continue
        dist, at = _distance(out, nominal)
        band = tol["robust_q_abs"]
        checks.append(
            Check(
                f"{cid}.deviation",
                "robustness",
                "PASS" if dist <= band else "FAIL",
                f"{_fmt(dist)} rad at t = {at:.3f} s",
                f"<= {band:g} rad",
                f"{what}: largest |q - q_nominal|",
            )
        )
        mine = runner.run(_ours(cand, "default"), ratio, ours=True)
        if mine.error:
            checks.append(
                Check(f"{cid}.acceptance", "robustness", "N/A", why=f"our loop stopped: {mine.error}")
            )
            continue
        now = {r.id: r.passed is True for r in run_checks(out.exchange, None, params) if r.id != "AC7"}
        base = {r.id: r.passed is True for r in run_checks(mine.exchange, None, params) if r.id != "AC7"}
        lost = sorted((k for k, v in base.items() if v and not now.get(k, False)), key=lambda k: int(k[2:]))
        checks.append(
            Check(
                f"{cid}.acceptance",
                "robustness",
                "FAIL" if lost else "PASS",
                f"{sum(now.values())} of {len(now)} pass (ours: {sum(base.values())})",
                "AC1-AC10 but AC7: each one that passes with our component under the same change",
                f"{what}: fails where ours passes: {', '.join(lost)}"
                if lost
                else f"{what}: every check that holds for our loop holds",
            )
        )
    return checks
