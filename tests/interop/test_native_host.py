"""The FMUs in a native (C) FMI 2.0 host: same results as fmpy, clean exits, non-zero exit on failure.

The host (``fmu_host.c``) is started either with an empty environment (``env -i``: the FMU binary finds
and starts Python itself, see ``fmus/c/python_host/fmi2_python_host.c``) or with
:func:`orchestrator.hostenv.host_process_environment` (``softarm env``, for older builds). The FMU code
runs in the same Python version with the same numpy in both hosts and the host only moves doubles
through the C ABI (printed with ``%.17g``, which round-trips), so the CSV must equal fmpy's run **exactly**.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.hostenv import host_environment

pytestmark = pytest.mark.interop

PLANT_OUTPUTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
PRESSURES = {"P1a": 2.0e5, "P1b": 1.5e5, "P2a": 2.2e5, "P2b": 1.0e5}
EXIT_LOAD, EXIT_FMI = 2, 3  # fmu_host's exit statuses (see fmu_host.c)


def plant_plan(make_plan, info, n_steps: int = 1000, **starts: float):
    """Open-loop plant run at 1 ms with constant pressures (set once, in initialisation mode)."""
    values = {**PRESSURES, "tau_ext1": 0.05, **starts}
    return make_plan(
        t0=0.0,
        h=1e-3,
        n_steps=n_steps,
        fmus={"plant": info},
        starts=[("plant", k, v) for k, v in values.items()],
        outputs=[("plant", v) for v in PLANT_OUTPUTS],
    )


def test_host_environment_names_existing_files() -> None:
    env = host_environment()
    assert set(env) == {"LD_PRELOAD", "PYTHONHOME", "PYTHONPATH"}
    assert Path(env["LD_PRELOAD"]).is_file() and "libpython" in Path(env["LD_PRELOAD"]).name
    assert (Path(env["PYTHONHOME"]) / "lib").is_dir()
    assert any((Path(p) / "numpy").is_dir() for p in env["PYTHONPATH"].split(os.pathsep))


def test_plant_in_native_host_equals_fmpy(native_host, make_plan, plant_info, fmpy_host, tmp_path) -> None:
    plan = plant_plan(make_plan, plant_info, m2=0.9)  # a non-default parameter travels too
    run = native_host.run(plan, tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.columns == plan.columns
    reference = fmpy_host(plan)
    assert run.data.shape == reference.shape == (1001, 1 + len(PLANT_OUTPUTS))
    np.testing.assert_array_equal(run.data[:, 0], np.arange(1001) * 1e-3)  # t_k = k h, no drift
    np.testing.assert_array_equal(run.data, reference)  # exact: see the module docstring
    assert np.ptp(run.data[:, 1]) > 0.05  # the arm moved: the comparison is not of constants


def test_native_host_exits_cleanly_every_time(native_host, make_plan, plant_info, tmp_path) -> None:
    plan = plant_plan(make_plan, plant_info, n_steps=200)
    results = [native_host.run(plan, tmp_path / f"run{i}") for i in range(10)]
    # a negative return code is a signal (e.g. -11 SIGSEGV at Py_Finalize during exit)
    codes = [r.returncode for r in results]
    assert codes == [0] * 10, [(c, signal.Signals(-c).name if c < 0 else "") for c in codes]
    assert all(np.array_equal(r.data, results[0].data) for r in results)


def test_native_host_exit_touches_freed_memory_only_without_the_repair(
    native_host, make_plan, plant_info, fmu_info_factory, memcheck, unrepair_fmu, tmp_path
) -> None:
    """valgrind on the C host: pythonfmu 0.7's exit-time double release, and its repair (fmus.unload_fix)."""
    broken = fmu_info_factory(unrepair_fmu(plant_info.path, tmp_path / "SoftArmPlant.fmu"))
    reports = {}

    def run(name: str, info) -> None:
        log = tmp_path / f"{name}.valgrind"
        plan = plant_plan(make_plan, info, n_steps=20)
        result = native_host.run(plan, tmp_path / name, runner=lambda argv, env: memcheck.run(argv, log, env))
        assert result.returncode == 0, result.stderr
        assert result.data is not None and result.data.shape == (21, 1 + len(PLANT_OUTPUTS))
        reports[name] = memcheck.freed_memory_reports(log)

    with ThreadPoolExecutor(2) as pool:  # two valgrind processes, one per core
        for job in [pool.submit(run, "repaired", plant_info), pool.submit(run, "unrepaired", broken)]:
            job.result()
    assert reports["repaired"] == []
    assert any("finalizePythonInterpreter" in r for r in reports["unrepaired"]), reports  # the check can fail


CLEAN: dict[str, str] = {}  # env -i: no PATH, LD_PRELOAD, PYTHONHOME or PYTHONPATH


def test_plant_in_clean_environment_equals_fmpy(
    native_host, make_plan, plant_info, fmpy_host, tmp_path
) -> None:
    plan = plant_plan(make_plan, plant_info, m2=0.9)
    run = native_host.run(plan, tmp_path, env=CLEAN)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))  # exact: see the module docstring
    assert np.ptp(run.data[:, 1]) > 0.05


def test_pythonfmu_binary_without_softarm_env_fails_the_load(
    native_host, make_plan, plant_info, fmu_info_factory, unrepair_fmu, tmp_path
) -> None:
    """Why the FMUs carry our binary: pythonfmu's does not link libpython (older builds need softarm env)."""
    old = fmu_info_factory(unrepair_fmu(plant_info.path, tmp_path / "SoftArmPlant.fmu"))
    run = native_host.run(plant_plan(make_plan, old, n_steps=5), tmp_path / "run", env=CLEAN)
    assert run.returncode == EXIT_LOAD, run.stderr
    assert "undefined symbol" in run.stderr


def with_record(info, fmu_info_factory, tmp_path: Path, record: str):
    """A copy of the FMU whose resources/softarm_python.txt is ``record``."""
    copy = tmp_path / info.path.name
    with zipfile.ZipFile(info.path) as src, zipfile.ZipFile(copy, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "resources/softarm_python.txt":
                data = record.encode()
            dst.writestr(item, data)
    return fmu_info_factory(copy)


GONE = (  # a recorded interpreter that no longer exists
    "executable=/nonexistent/bin/python3\nlibpython=/nonexistent/lib/libpython3.11.so.1.0\nprefix=/nonexistent\n"
)


def test_override_variable_points_the_fmu_at_an_interpreter(
    native_host, make_plan, plant_info, fmu_info_factory, fmpy_host, tmp_path
) -> None:
    # the recorded interpreter is gone and PATH finds no python3: only SOFTARM_PYTHON can work
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    plan = plant_plan(make_plan, info, n_steps=200)
    env = {"PATH": str(tmp_path / "empty"), "SOFTARM_PYTHON": sys.executable}
    run = native_host.run(plan, tmp_path / "run", env=env)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))


def test_python3_on_path_is_the_fallback(
    native_host, make_plan, plant_info, fmu_info_factory, fmpy_host, tmp_path
) -> None:
    # an FMU copied to another machine: its recorded interpreter is gone, python3 on PATH has numpy
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    plan = plant_plan(make_plan, info, n_steps=200)
    assert (Path(sys.executable).parent / "python3").is_file()
    run = native_host.run(plan, tmp_path / "run", env={"PATH": str(Path(sys.executable).parent)})
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))


def test_no_interpreter_is_a_logged_instantiate_error(
    native_host, make_plan, plant_info, fmu_info_factory, tmp_path
) -> None:
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    env = {"PATH": str(tmp_path / "empty")}
    run = native_host.run(plant_plan(make_plan, info, n_steps=5), tmp_path / "run", env=env)
    assert run.returncode == EXIT_FMI, run.stderr  # a normal exit, not a signal
    assert "fmi2Instantiate of instance 'plant' failed" in run.stderr
    message = next(line for line in run.stderr.splitlines() if "no usable Python" in line)
    for searched in (
        "SOFTARM_PYTHON is not set",
        "/nonexistent/bin/python3",
        "no python3 on PATH=",
        "SOFTARM_PYTHON=",
    ):
        assert searched in message, message


def test_interpreter_without_numpy_is_a_logged_instantiate_error(
    native_host, make_plan, plant_info, fmu_info_factory, tmp_path
) -> None:
    bare = tmp_path / "bare"  # the same Python, an environment without numpy
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True, timeout=300)
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    env = {"PATH": str(tmp_path / "empty"), "SOFTARM_PYTHON": str(bare / "bin" / "python")}
    run = native_host.run(plant_plan(make_plan, info, n_steps=5), tmp_path / "run", env=env)
    assert run.returncode == EXIT_FMI, run.stderr
    assert f"(a) SOFTARM_PYTHON={bare / 'bin' / 'python'}: " in run.stderr
    assert "has no numpy" in run.stderr


def invalid_accesses(log: Path) -> list[str]:
    """valgrind reports of an invalid read or write (any address, freed or not).

    Left out: the dynamic loader's word-wise ``strncmp`` in ``is_dst`` (``dl-load.c``), which reads up
    to 7 bytes past the end of an rpath string while libpython's dependencies are mapped: a read inside
    the same aligned word that cannot fault, a known valgrind false positive of glibc's ld.so.
    """
    reports, current = [], []
    for line in [*log.read_text(encoding="utf-8", errors="replace").splitlines(), ""]:
        text = re.sub(r"^==\d+== ?", "", line)
        if text.strip():
            current.append(text)
            continue
        loader = len(current) > 2 and "strncmp" in current[1] and "(dl-load.c:" in current[2]
        if current and current[0].startswith(("Invalid read", "Invalid write")) and not loader:
            reports.append("\n".join(current))
        current = []
    return reports


def test_invalid_access_filter_keeps_real_reports(tmp_path) -> None:
    """Negative control of :func:`invalid_accesses`: a real report is kept, the loader's is not."""
    log = tmp_path / "fake.valgrind"
    log.write_text(
        "==7== Invalid write of size 4\n==7==    at 0x1: fmi2DoStep (softarm_fmu.c:1)\n"
        "==7==    by 0x2: main\n"
        "==7== \n==7== Invalid read of size 8\n==7==    at 0x3: strncmp (strcmp-sse2.S:160)\n"
        "==7==    by 0x4: is_dst (dl-load.c:216)\n==7== \n",
        encoding="utf-8",
    )
    assert [r.splitlines()[0] for r in invalid_accesses(log)] == ["Invalid write of size 4"]


def test_clean_environment_run_has_no_invalid_access_under_valgrind(
    native_host, make_plan, plant_info, controller_info, memcheck, tmp_path
) -> None:
    log = tmp_path / "clean.valgrind"
    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=20)
    # memcheck adds only PYTHONMALLOC=malloc (so that valgrind sees Python's blocks)
    run = native_host.run(
        plan, tmp_path / "run", env=CLEAN, runner=lambda argv, env: memcheck.run(argv, log, env)
    )
    assert run.returncode == 0, run.stderr
    assert run.data is not None and run.data.shape[0] == 21
    text = log.read_text(encoding="utf-8", errors="replace")
    assert "ERROR SUMMARY" in text  # valgrind ran to the end
    assert invalid_accesses(log) == []
    assert memcheck.freed_memory_reports(log) == []


def test_bad_parameter_exits_non_zero(native_host, make_plan, plant_info, tmp_path) -> None:
    run = native_host.run(plant_plan(make_plan, plant_info, n_steps=5, m1=-1.0), tmp_path)
    assert run.returncode == EXIT_FMI, run.stderr
    assert "m1 = -1.0 is not allowed" in run.stderr
    # the FMU logs the error at exitInitializationMode and refuses every doStep (fmus/slave_base.py:
    # raising into pythonfmu 0.7 corrupts the interpreter), so the host stops at the latest at t = 0
    assert re.search(
        r"fmu_host: fmi2(ExitInitializationMode|DoStep) of instance 'plant' at t = 0 s", run.stderr
    )


def test_failing_step_exits_non_zero(native_host, make_plan, plant_info, tmp_path) -> None:
    # agonists at full pressure drive both joints out of their range within 2 s
    plan = plant_plan(make_plan, plant_info, n_steps=2000, P1a=6e5, P2a=6e5)
    run = native_host.run(plan, tmp_path)
    assert run.returncode == EXIT_FMI, run.stderr
    assert "left its admissible range" in run.stderr and "fmi2DoStep of instance 'plant'" in run.stderr


def test_corrupted_fmu_code_exits_non_zero(
    native_host, make_plan, plant_fmu, fmu_info_factory, tmp_path
) -> None:
    broken = tmp_path / "SoftArmPlant.fmu"
    shutil.copy(plant_fmu, broken)
    with zipfile.ZipFile(plant_fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename.endswith("/fmus/plant_fmu.py"):  # in the FMU's bundle
                data = data.replace(b"class SoftArmPlant(", b"class SoftArmPlant((")  # a syntax error
            dst.writestr(item, data)
    run = native_host.run(plant_plan(make_plan, fmu_info_factory(broken), n_steps=5), tmp_path / "run")
    assert run.returncode == EXIT_FMI, run.stderr
    assert "fmi2Instantiate of instance 'plant' failed" in run.stderr
    assert "SyntaxError" in run.stderr  # pythonfmu logs the traceback through the logger callback


CONTROLLER_OUTPUTS = (
    "P1a",
    "P1b",
    "P2a",
    "P2b",
    "q1d",
    "q2d",
    "Sd1",
    "Sd2",
    *(f"pihat{j}" for j in range(1, 9)),
    "nu1",
    "nu2",
    "S1hat",
    "S2hat",
)
MEASURED = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")


def loop_plan(make_plan, plant_info, controller_info, n_steps: int, **controller_values):
    """The closed loop of the FMU contract in the S13 order (controller first), recording both sides."""
    return make_plan(
        t0=0.0,
        h=1e-3,
        n_steps=n_steps,
        fmus={"controller": controller_info, "plant": plant_info},
        starts=[("controller", k, v) for k, v in controller_values.items()],
        connections=[("plant", v, "controller", v) for v in MEASURED]
        + [("controller", v, "plant", v) for v in PRESSURES],
        order=["controller", "plant"],
        outputs=[("plant", v) for v in PLANT_OUTPUTS] + [("controller", v) for v in CONTROLLER_OUTPUTS],
    )


def test_controller_in_native_host_equals_fmpy(
    native_host, make_plan, controller_info, fmpy_host, tmp_path
) -> None:
    # constant measured state slightly off the reference start, a String and an Integer parameter set
    inputs = {"q1": 0.86, "q2": 1.33, "q1dot": 1.2, "q2dot": 1.0, "S1": 8.0, "S2": 5.0}
    plan = make_plan(
        t0=0.0,
        h=1e-3,
        n_steps=500,
        fmus={"controller": controller_info},
        starts=[
            ("controller", "delay_compensation", "euler"),
            ("controller", "Sd1_switches", 1),
            *(("controller", k, v) for k, v in inputs.items()),
        ],
        outputs=[("controller", v) for v in CONTROLLER_OUTPUTS],
    )
    run = native_host.run(plan, tmp_path)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))  # exact: see the module docstring
    assert np.ptp(run.data[:, 1]) > 1e3  # P1a moves (Pa): the adaptation acts on the constant error


def test_wired_loop_in_native_host_equals_fmpy_and_our_master(
    native_host, make_plan, plant_info, controller_info, fmpy_host, scenario, tmp_path
) -> None:
    from softarm.orchestrator.master import simulate

    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=2000)
    # the plant starts on the reference trajectory, as the shipped scenario sets it up
    plan.starts += [("plant", k, v) for k, v in scenario("default").component("plant").parameters.items()]
    run = native_host.run(plan, tmp_path)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))
    # our master (Gauss-Seidel, the same S13 order) on the shipped scenario: row k holds q_k as well
    master = simulate(scenario("default", "experiment.stop=2.0"))
    for j, column in enumerate(plan.columns):
        if column.startswith("plant.") and column.split(".")[1] in ("q1", "q2", "q1dot", "q2dot"):
            np.testing.assert_array_equal(run.data[:, j], master[column], err_msg=column)


def test_wired_loop_exits_cleanly_every_time(
    native_host, make_plan, plant_info, controller_info, tmp_path
) -> None:
    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=200)
    codes = [native_host.run(plan, tmp_path / f"run{i}").returncode for i in range(5)]
    codes += [native_host.run(plan, tmp_path / f"clean{i}", env=CLEAN).returncode for i in range(5)]
    assert codes == [0] * 10, [(c, signal.Signals(-c).name if c < 0 else "") for c in codes]


def test_wired_loop_in_clean_environment_equals_fmpy(
    native_host, make_plan, plant_info, controller_info, fmpy_host, tmp_path
) -> None:
    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=2000)
    run = native_host.run(plan, tmp_path, env=CLEAN)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))  # exact: see the module docstring


def test_bad_controller_option_exits_non_zero(
    native_host, make_plan, plant_info, controller_info, tmp_path
) -> None:
    run = native_host.run(
        loop_plan(make_plan, plant_info, controller_info, 5, delay_compensation="smith"), tmp_path
    )
    assert run.returncode == EXIT_FMI, run.stderr
    assert "delay_compensation" in run.stderr and "smith" in run.stderr


def test_plant_alone_with_its_defaults_stays_at_rest_in_a_clean_environment(
    native_host, make_plan, plant_info, fmpy_host, tmp_path
) -> None:
    # what a C tool does with the FMU alone (the Compliance Checker: -h 1e-3): no start value set,
    # 10 s at 1 ms (a quarter of the default experiment, which test_standalone.py runs in fmpy)
    outputs = [("plant", v) for v in PLANT_OUTPUTS]
    plan = make_plan(t0=0.0, h=1e-3, n_steps=10000, fmus={"plant": plant_info}, outputs=outputs)
    run = native_host.run(plan, tmp_path, env=CLEAN)
    assert run.returncode == 0, run.stderr
    assert run.data[-1, 0] == pytest.approx(10.0, abs=1e-9)  # t_k = k h: every step ran
    # at rest at its initial posture: the holding pressures balance gravity to rounding (~1e-13 rad)
    q = run.data[:, 1:3]
    assert np.max(np.abs(q - q[0])) < 1e-9 and np.max(np.abs(run.data[:, 3:5])) < 1e-9
    np.testing.assert_array_equal(run.data, fmpy_host(plan))  # exact: see the module docstring


# ---------------------------------------------------------------- host errors and interpreter discovery
def test_plant_and_controller_instantiated_at_once_from_two_threads(
    native_host, make_plan, plant_info, controller_info, fmpy_host, tmp_path
) -> None:
    """Both binaries start Python at the same moment (env -i): one interpreter, started once, no crash."""
    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=50)
    plan.directives.append("threads\t1")
    reference = fmpy_host(plan)
    runs = [native_host.run(plan, tmp_path / f"run{i}", env=CLEAN) for i in range(6)]
    codes = [r.returncode for r in runs]
    assert codes == [0] * 6, [
        (c, signal.Signals(-c).name if c < 0 else "", r.stderr[-2000:])
        for c, r in zip(codes, runs, strict=True)
    ]
    for run in runs:
        np.testing.assert_array_equal(run.data, reference)  # exact: see the module docstring


def test_instance_name_that_is_not_utf8_is_refused(native_host, make_plan, plant_info, tmp_path) -> None:
    plan = plant_plan(make_plan, plant_info, n_steps=5)
    plan.directives.append("rename\tplant\t" + "Gelenkü".encode("latin-1").hex())  # not UTF-8 (0xfc)
    run = native_host.run(plan, tmp_path)
    assert run.returncode == EXIT_FMI, run.stderr  # a refused fmi2Instantiate, not a signal
    assert "the instance name is not UTF-8 text (byte 6 is 0xfc)" in run.stderr
    assert "fmi2Instantiate of instance 'plant' failed" in run.stderr


def test_utf8_instance_name_is_accepted(native_host, make_plan, plant_info, fmpy_host, tmp_path) -> None:
    """Negative control of the refusal above: the same name in UTF-8 runs."""
    plan = plant_plan(make_plan, plant_info, n_steps=5)
    plan.directives.append("rename\tplant\t" + "Gelenkü".encode().hex())
    run = native_host.run(plan, tmp_path)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))


def broken_numpy_env(python: str, where: Path) -> Path:
    """A virtual environment of ``python`` whose numpy is found but raises at import; its interpreter."""
    subprocess.run([python, "-m", "venv", "--without-pip", str(where)], check=True, timeout=300)
    site = subprocess.run(
        [str(where / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    ).stdout.strip()
    package = Path(site) / "numpy"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text('raise ImportError("this numpy is broken on purpose")\n')
    return where / "bin" / "python"


def test_override_with_a_broken_numpy_falls_back_to_the_build_interpreter(
    native_host, make_plan, plant_info, fmpy_host, tmp_path
) -> None:
    """A venv of the same Python whose numpy raises: skipped, the recorded interpreter runs the FMU."""
    broken = broken_numpy_env(sys._base_executable, tmp_path / "broken")
    plan = plant_plan(make_plan, plant_info, n_steps=100)
    run = native_host.run(
        plan, tmp_path / "run", env={"PATH": str(tmp_path / "empty"), "SOFTARM_PYTHON": str(broken)}
    )
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))


def test_override_with_another_python_that_cannot_import_numpy_falls_back(
    native_host, make_plan, plant_info, fmpy_host, tmp_path
) -> None:
    """Another Python (another libpython) that finds numpy but cannot import it: no second interpreter
    is started in the process (that aborted it); the fallback runs the FMU."""
    other = shutil.which("python3", path="/usr/bin")
    if other is None or Path(other).resolve() == Path(sys._base_executable).resolve():
        pytest.skip("no second Python installation in /usr/bin")
    broken = broken_numpy_env(other, tmp_path / "other")
    plan = plant_plan(make_plan, plant_info, n_steps=100)
    run = native_host.run(
        plan, tmp_path / "run", env={"PATH": str(tmp_path / "empty"), "SOFTARM_PYTHON": str(broken)}
    )
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(run.data, fmpy_host(plan))


def test_broken_numpy_is_named_when_nothing_else_is_left(
    native_host, make_plan, plant_info, fmu_info_factory, tmp_path
) -> None:
    broken = broken_numpy_env(sys._base_executable, tmp_path / "broken")
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    env = {"PATH": str(tmp_path / "empty"), "SOFTARM_PYTHON": str(broken)}
    run = native_host.run(plant_plan(make_plan, info, n_steps=5), tmp_path / "run", env=env)
    assert run.returncode == EXIT_FMI, run.stderr
    assert f"{broken} cannot import numpy (ImportError: this numpy is broken on purpose)" in run.stderr


def test_override_that_never_answers_is_killed_after_the_time_out(
    native_host, make_plan, plant_info, fmu_info_factory, tmp_path
) -> None:
    """SOFTARM_PYTHON naming a program that never exits: the probe is bounded and its process killed."""
    pid_file = tmp_path / "sleeper.pid"
    sleeper = tmp_path / "sleeper"
    sleeper.write_text(f"#!/bin/sh\necho $$ > {pid_file}\nexec sleep 100000\n")
    sleeper.chmod(0o755)
    info = with_record(plant_info, fmu_info_factory, tmp_path, GONE)
    env = {"PATH": "/usr/bin:/bin", "SOFTARM_PYTHON": str(sleeper), "SOFTARM_PYTHON_TIMEOUT": "1"}
    # PATH has sleep and sh; its python3 (if any) is tried as (c) and has no numpy or works: either way the
    # run is decided without waiting for the sleeper
    run = native_host.run(plant_plan(make_plan, info, n_steps=5), tmp_path / "run", env=env, timeout=240)
    assert f"(a) SOFTARM_PYTHON={sleeper}: {sleeper} did not answer within 1 s (killed" in run.stderr
    # no process left behind (the pid file is missing only if the machine was too busy to start the
    # script within the second: then there was nothing to kill)
    if pid_file.exists():
        assert not Path(f"/proc/{int(pid_file.read_text())}").exists()


PROBES = ("get_before_setup", "null_values", "string_null", "free_twice")


def probed_plan(make_plan, plant_info, controller_info):
    """The loop with every host-error probe on both instances (see fmu_host.c)."""
    plan = loop_plan(make_plan, plant_info, controller_info, n_steps=5)
    for name, info, string in (
        ("plant", plant_info, None),
        ("controller", controller_info, "delay_compensation"),
    ):
        real = info.vr["q1"] if name == "plant" else info.vr["P1a"]
        plan.directives += [
            f"probe\tget_before_setup\t{name}\t{real}",
            f"probe\tnull_values\t{name}\t{real}",
            f"probe\tfree_twice\t{name}",
        ]
        if string:
            plan.directives.append(f"probe\tstring_null\t{name}\t{info.vr[string]}")
    return plan


def check_probes(stderr: str) -> None:
    for name in ("plant", "controller"):
        assert f"probe get_before_setup of '{name}': error (value -12345)" in stderr  # nothing written
        assert f"probe null_values of '{name}': get error" in stderr
        assert f"probe null_values of '{name}': set error" in stderr
        assert f"probe free_twice of '{name}': survived" in stderr
    assert "fmi2GetReal: the value array is NULL with nvr = 1" in stderr
    assert "fmi2FreeInstance: this instance was freed already" in stderr
    assert "probe string_null of 'controller': set error" in stderr
    assert "fmi2SetString: value 0 (value reference" in stderr and "is NULL" in stderr
    assert "fmi2GetReal is not allowed in state 'instantiated'" in stderr
    # the refused set stored nothing: the string keeps its start value
    assert "probe string_null of 'controller': get ok (value \"none\")" in stderr


def test_forbidden_host_calls_are_refused_and_survived(
    native_host, make_plan, plant_info, controller_info, fmpy_host, tmp_path
) -> None:
    plan = probed_plan(make_plan, plant_info, controller_info)
    run = native_host.run(plan, tmp_path, env=CLEAN)
    assert run.returncode == 0, run.stderr
    check_probes(run.stderr)
    plain = loop_plan(make_plan, plant_info, controller_info, n_steps=5)
    np.testing.assert_array_equal(run.data, fmpy_host(plain))  # the refused calls changed nothing


def test_forbidden_host_calls_and_threads_under_valgrind(
    native_host, make_plan, plant_info, controller_info, memcheck, tmp_path
) -> None:
    log = tmp_path / "probes.valgrind"
    plan = probed_plan(make_plan, plant_info, controller_info)
    plan.directives.append("threads\t1")
    run = native_host.run(
        plan, tmp_path / "run", env=CLEAN, runner=lambda argv, env: memcheck.run(argv, log, env)
    )
    assert run.returncode == 0, run.stderr
    check_probes(run.stderr)
    assert "ERROR SUMMARY" in log.read_text(encoding="utf-8", errors="replace")  # valgrind ran to the end
    assert invalid_accesses(log) == []
    assert memcheck.freed_memory_reports(log) == []
