"""Every bad FMI call (docs/reliability.md) and every call FMI 2.0 forbids in the current state, as a host
makes it.

Each case runs in its own subprocess (``call_sequence_child.py``) on the built FMUs through fmpy's
``FMU2Slave`` (ctypes), and then keeps that process busy (more calls, reset and a whole run, a second
instance, gc, freeInstance, interpreter exit). Every subprocess must exit normally, print ``clean``,
and the offending call must return the documented status with the documented message logged.

The status depends on the binary the FMU carries: the softarm C binary (``fmus/c/python_host/``) turns the
slave's :class:`fmus.slave_base.FmiCallError` into fmi2Error (3); pythonfmu's own binary (the fallback
build without a C compiler, not hardened) cannot return fmi2Error without corrupting the heap, so the
slave logs the same message with status fmi2Error, does nothing and the call returns fmi2OK (doStep:
fmi2Discard). The binary is recognised by comparing it with pythonfmu's shipped, repaired one.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
import pythonfmu
from softarm.fmus.unload_fix import patch_unload_hook

CHILD = Path(__file__).with_name("call_sequence_child.py")
SHIPPED = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
OK, DISCARD, ERROR = 0, 2, 3

# case -> (FMUs it applies to, status under the C binary, status under pythonfmu's binary or None where
# that binary is not hardened, message pattern; {n} is the FMU's highest value reference)
CASES: dict[str, tuple[tuple[str, ...], int, int | None, str]] = {
    "get_real_unknown_vr": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2GetReal: value reference 99999 does not exist \(this FMU has 0\.\.{n}\)$",
    ),
    "set_real_unknown_vr": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetReal: value reference 99999 does not exist \(this FMU has 0\.\.{n}\)$",
    ),
    "get_integer_of_a_real": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2GetInteger: value reference \d+ is \w+, a Real variable, not Integer$",
    ),
    "get_boolean_of_a_real": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2GetBoolean: value reference \d+ is \w+, a Real variable, not Boolean$",
    ),
    "get_string_of_a_real": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2GetString: value reference \d+ is \w+, a Real variable, not String$",
    ),
    "set_integer_of_a_real": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetInteger: value reference \d+ is \w+, a Real variable, not Integer$",
    ),
    "set_real_of_an_output": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetReal: \w+ \(value reference \d+\) has causality output: it cannot be set$",
    ),
    "set_m1_after_init": (
        ("plant",),
        ERROR,
        OK,
        r"^fmi2SetReal: m1 \(value reference 0\) is a fixed parameter and can be set only before "
        r"fmi2ExitInitializationMode, not in state 'step complete'$",
    ),
    "set_lambda1_after_init": (
        ("controller",),
        ERROR,
        OK,
        r"^fmi2SetReal: Lambda1 \(value reference \d+\) is a fixed parameter .* 'step complete'$",
    ),
    "set_t_after_init": (
        ("controller",),
        ERROR,
        OK,
        r"^fmi2SetReal: T \(value reference \d+\) is a fixed parameter .* 'step complete'$",
    ),
    "set_string_option_after_init": (
        ("controller",),
        ERROR,
        OK,
        r"^fmi2SetString: stiffness_source \(value reference \d+\) is a fixed parameter .* 'step complete'$",
    ),
    "do_step_after_terminate": (
        ("plant", "controller"),
        ERROR,
        DISCARD,
        r"^fmi2DoStep is not allowed in state 'terminated'$",
    ),
    "second_exit_initialization_mode": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2ExitInitializationMode is not allowed in state 'step complete'$",
    ),
    "setup_experiment_after_init": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetupExperiment is not allowed in state 'step complete'$",
    ),
    "do_step_before_exit_initialization": (
        ("plant", "controller"),
        ERROR,
        DISCARD,
        r"^fmi2DoStep is not allowed in state 'initialization mode'$",
    ),
    "do_step_before_initialization": (
        ("plant", "controller"),
        ERROR,
        DISCARD,
        r"^fmi2DoStep is not allowed in state 'instantiated'$",
    ),
    "terminate_before_initialization": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2Terminate is not allowed in state 'instantiated'$",
    ),
    "do_step_wrong_time": (
        ("plant", "controller"),
        ERROR,
        DISCARD,
        r"^fmi2DoStep at t = 0\.5 s, but this FMU is at t = 0\.0 s: communication points must follow",
    ),
    "do_step_negative_size": (
        ("plant", "controller"),
        ERROR,
        DISCARD,
        r"^fmi2DoStep at t = 0\.0 s: communicationStepSize = -0\.001 s must be finite and > 0$",
    ),
    # pythonfmu's binary calls this on the class, with no instance to log through: not hardened there
    "deserialize_garbage": (
        ("plant", "controller"),
        ERROR,
        None,
        r"^fmi2DeSerializeFMUstate: the 66 bytes are not a serialized softarm FMU state \(",
    ),
    "set_state_of_another_fmu": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetFMUstate: the FMU state belongs to SoftArm(Plant|Controller) "
        r"\(a different variable list\), "
        r"not to this SoftArm(Plant|Controller)$",
    ),
    "set_serialized_state_of_another_fmu": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetFMUstate: the FMU state belongs to SoftArm",
    ),
    "set_partial_state": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetFMUstate: the FMU state is partial: (m1|R1) missing$",
    ),
    # a state this FMU made holds finite Reals only; a repeated key counts as json.loads reads it (the last)
    "set_state_with_a_non_finite_real": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetFMUstate: the FMU state's (m1|R1) = nan is not finite: nothing was changed$",
    ),
    "set_state_with_a_repeated_key": (
        ("plant", "controller"),
        ERROR,
        OK,
        r"^fmi2SetFMUstate: the FMU state's (m1|R1) = nan is not finite: nothing was changed$",
    ),
    "plant_huge_step": (
        ("plant",),
        ERROR,
        DISCARD,
        r"^fmi2DoStep at t = 0\.0 s: step size h = 10000000\.0 s needs ceil\(h/h_max\) = 1e\+10 sub-steps of "
        r"h_max = 0\.001 s, more than the limit 100000 per doStep \(h <= 100 s\)$",
    ),
    # every doStep has a bound on its work: the controller's samples as the plant's sub-steps
    "controller_huge_step": (
        ("controller",),
        ERROR,
        DISCARD,
        r"^fmi2DoStep at t = 0\.0 s: step size h = 10000000\.0 s needs round\(h/T\) = 1e\+10 samples of "
        r"T = 0\.001 s, more than the limit 100000 per doStep \(h <= 100 s\)$",
    ),
    "controller_tiny_sample_period": (
        ("controller",),
        ERROR,
        DISCARD,
        r"^fmi2DoStep at t = 0\.0 s: step size h = 0\.001 s needs round\(h/T\) = 1e\+09 samples of "
        r"T = 1e-12 s, more than the limit 100000 per doStep \(h <= 1e-07 s\)$",
    ),
    "plant_tiny_h_max": (
        ("plant",),
        ERROR,
        OK,
        r"^exitInitializationMode failed: h_max = 1e-300 s is not allowed: it must lie in \[1e-07, 1\] s$",
    ),
    # a failed step is fmi2Discard on both binaries (FMI: the master may retry from a saved state)
    "controller_nan_measured_stiffness": (
        ("controller",),
        DISCARD,
        DISCARD,
        r"^doStep\(0 s, 0\.001 s\) failed: controller input S1 = nan is not finite$",
    ),
    "controller_huge_velocity": (
        ("controller",),
        DISCARD,
        DISCARD,
        r"^doStep\(0 s, 0\.001 s\) failed: controller input q1dot = 1e\+300 is not allowed: its magnitude "
        r"must be <= 1e\+06 \(SI units\)$",
    ),
    # pythonfmu's binary hides the GUID from Python: only the C binary checks it
    "wrong_guid": (
        ("plant", "controller"),
        ERROR,
        None,
        # str.format pattern ({n}): literal braces doubled
        r"^fmi2Instantiate: GUID '\{{00000000-0000-0000-0000-000000000000\}}' does not match this FMU's "
        r"modelDescription\.xml \(SoftArm(Plant|Controller) has GUID '[0-9a-f-]+'\)$",
    ),
}


def binary_kind(fmu: Path) -> str:
    """``"pythonfmu"`` for pythonfmu's shipped binary (repaired by the build), else ``"softarm"``."""
    with zipfile.ZipFile(fmu) as archive:
        (name,) = [n for n in archive.namelist() if n.startswith("binaries/linux64/")]
        image = archive.read(name)
    return "pythonfmu" if image == patch_unload_hook(SHIPPED.read_bytes())[0] else "softarm"


def run_case(fmu: Path, other: Path, case: str, argv_prefix: tuple[str, ...] = ()) -> dict:
    proc = subprocess.run(
        [*argv_prefix, sys.executable, str(CHILD), str(fmu), str(other), case],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    # the process survives everything: a normal exit, after gc, freeInstance and interpreter shutdown
    assert proc.returncode == 0, f"{case}: exit {proc.returncode}\n{proc.stderr[-3000:]}"
    lines = proc.stdout.strip().splitlines()
    assert lines and lines[-1] == "clean", proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-2])


PARAMS = [
    pytest.param(name, case, id=f"{name}-{case}") for case, (fmus, *_rest) in CASES.items() for name in fmus
]


@pytest.mark.parametrize(("which", "case"), PARAMS)
def test_bad_call_gets_its_status_and_message_and_the_process_lives_on(
    which: str, case: str, plant_fmu: Path, controller_fmu: Path
) -> None:
    fmu, other = (plant_fmu, controller_fmu) if which == "plant" else (controller_fmu, plant_fmu)
    _, c_status, legacy_status, pattern = CASES[case]
    kind = binary_kind(fmu)
    expected = c_status if kind == "softarm" else legacy_status
    if expected is None:
        # not part of the fallback's promise: the README lists it as not hardened there
        pytest.xfail(f"{case}: pythonfmu's binary is not hardened for this call")
    highest = len(fmpy.read_model_description(str(fmu)).modelVariables) - 1
    report = run_case(fmu, other, case)
    assert report["status"] == expected, report
    # exactly one line about the violation, with the call, the argument and why
    errors = [m for m in report["messages"] if re.search(pattern.format(n=highest), m)]
    assert len(errors) == 1, (pattern, report["messages"])
    # the instance stays usable: a get, a reset and a complete run afterwards, and a second instance
    assert report["after"] == OK and report["reset"] == OK, report
    assert report["rerun"] == report["second"], report  # two fresh runs of the same FMU: identical
    if "unchanged" in report:
        assert report["unchanged"], report  # a refused set changes nothing
    if case == "plant_tiny_h_max":
        assert report["then_do_step"][0] == (ERROR if kind == "softarm" else DISCARD), report
        assert "fmi2DoStep is not allowed in state 'error' (exitInitializationMode failed" in str(report)
    if case == "wrong_guid":
        assert report["host_error"] == "Failed to instantiate model", report  # fmi2Instantiate gave NULL
    if case == "controller_huge_velocity":
        assert all(v == v for v in report["pressures"]), report  # no NaN left in the outputs


def test_the_cases_cover_the_issue() -> None:
    # the documented list, each for both FMUs where it applies (a guard against dropping a case)
    assert len(PARAMS) == 54
    assert {f for fmus, *_ in CASES.values() for f in fmus} == {"plant", "controller"}


# a handful of the cases under valgrind: the state calls (pointers into Python objects), a refused
# getter, a refused step; every access valid (an embedded interpreter gives no invalid read or write)
VALGRIND_CASES = [
    ("plant", "get_real_unknown_vr"),
    ("plant", "set_state_of_another_fmu"),
    ("controller", "set_partial_state"),
    ("controller", "do_step_after_terminate"),
]


def invalid_accesses(log: Path) -> list[str]:
    """memcheck's invalid read/write/free reports in ``log``, without the dynamic loader's own.

    ld.so's word-wise ``strncmp`` in ``is_dst`` (dl-load.c, while it expands an RPATH) reads past the
    end of a string on purpose; memcheck reports it in every process that dlopens a library with an
    RPATH, whatever the library does, so those reports say nothing about the FMU.
    """
    reports, current = [], []
    for line in log.read_text(encoding="utf-8", errors="replace").splitlines():
        text = re.sub(r"^==\d+== ?", "", line)
        if re.match(r"Invalid (read|write|free)|Jump to the invalid", text):
            current = [text]
        elif current and text.strip():
            current.append(text)
            continue
        elif current:
            if not any("(dl-load.c:" in t for t in current[1:3]):
                reports.append("\n".join(current))
            current = []
    if current and not any("(dl-load.c:" in t for t in current[1:3]):
        reports.append("\n".join(current))
    return reports


def test_bad_calls_under_valgrind_make_no_invalid_access(
    plant_fmu: Path, controller_fmu: Path, memcheck, tmp_path: Path
) -> None:
    from concurrent.futures import ThreadPoolExecutor

    fmus = {"plant": (plant_fmu, controller_fmu), "controller": (controller_fmu, plant_fmu)}
    legacy = binary_kind(plant_fmu) == "pythonfmu"

    def run(which: str, case: str) -> tuple[str, list[str], dict]:
        log = tmp_path / f"{which}-{case}.valgrind"
        proc = memcheck.run([sys.executable, str(CHILD), *map(str, fmus[which]), case], log)
        assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-3000:]
        report = json.loads(proc.stdout.strip().splitlines()[-2])
        return case, invalid_accesses(log) + memcheck.freed_memory_reports(log), report

    cases = [*VALGRIND_CASES, ("plant", "deserialize_garbage")] if legacy else VALGRIND_CASES
    with ThreadPoolExecutor(2) as pool:  # two valgrind processes, one per core
        results = list(pool.map(lambda args: run(*args), cases))
    for case, problems, report in results:
        if case == "deserialize_garbage" and legacy:
            # the negative control: an exception that reaches pythonfmu's binary (fmi2Fatal) corrupts
            # the heap, and the check sees it (freed memory read by the garbage collector at exit)
            assert report["status"] == 4 and problems, (case, report)
        else:
            assert report["status"] in (OK, DISCARD, ERROR) and report["messages"], (case, report)
            assert problems == [], (case, problems)
