"""A third-party FMU, not written here, wired with ours through the softarm master.

The FMU is UniFMU's (https://github.com/INTO-CPS-Association/unifmu, from PyPI) Python example, an adder
(``real_c = real_a + real_b``, the same for Integer, Boolean and String). Its binary is UniFMU's Rust
library, which runs the model in a separate backend process over ZeroMQ: nothing of pythonfmu, fmpy or
this repository is in it. The master wires it to the plant's joint angles, so ``real_c`` is the
absolute angle of link 2, and its Integer, Boolean and String inputs stay unconnected at their start
values.

The run happens in a child process with a timeout: a backend that cannot start leaves UniFMU's binary
waiting for its handshake, which must fail the test, not hang the session.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.interop

N_STEPS = 300

RUN = """
import json, sys
from softarm.orchestrator.master import simulate
from softarm.orchestrator.system import system_from_dict
request = json.loads(open(sys.argv[1]).read())
results = simulate(system_from_dict(request["system"]), validate=True)
json.dump({"columns": list(results.columns), "data": results.data.tolist()}, open(request["out"], "w"))
"""


@pytest.fixture(scope="module")
def adder_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """UniFMU's generated Python example, packed as an FMU, its backend on this interpreter."""
    unifmu = shutil.which("unifmu", path=str(Path(sys.executable).parent))
    if unifmu is None:
        pytest.fail("the unifmu command is missing: install the test extra (pip install -e '.[test]')")
    root = tmp_path_factory.mktemp("unifmu")
    subprocess.run([unifmu, "generate", "python", str(root / "adder")], check=True, capture_output=True)
    launch = root / "adder" / "resources" / "launch.toml"
    # UniFMU's README: choose the backend and the interpreter in launch.toml. The ZeroMQ backend needs
    # only pyzmq; this interpreter has it (the grpc backend's generated code predates protobuf 4)
    text = launch.read_text(encoding="utf-8").replace('backend = "grpc"', 'backend = "zmq"')
    text = text.replace(
        'linux = ["python3", "backend_schemaless_rpc.py"]',
        f'linux = ["{sys.executable}", "backend_schemaless_rpc.py"]',
    )
    assert sys.executable in text and 'backend = "zmq"' in text, "UniFMU's launch.toml changed its layout"
    launch.write_text(text, encoding="utf-8")
    fmu = root / "Adder.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted((root / "adder").rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(root / "adder").as_posix())
    return fmu


def run_system(system: dict, workdir: Path) -> dict[str, np.ndarray]:
    workdir.mkdir(parents=True, exist_ok=True)
    request = workdir / "request.json"
    out = workdir / "result.json"
    request.write_text(json.dumps({"system": system, "out": str(out)}), encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-c", RUN, str(request)],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=Path(__file__).resolve().parents[2],
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text(encoding="utf-8"))
    data = np.array(result["data"])
    return {name: data[:, j] for j, name in enumerate(result["columns"])}


def arm_with_adder(plant_fmu: Path, controller_fmu: Path, adder_fmu: Path, algorithm: str) -> dict:
    loop = [f"plant.{v} -> controller.{v}" for v in ("q1", "q2", "q1dot", "q2dot", "S1", "S2")]
    loop += [f"controller.{p} -> plant.{p}" for p in ("P1a", "P1b", "P2a", "P2b")]
    return {
        "experiment": {
            "start": 0.0,
            "stop": N_STEPS * 1e-3,
            "step": 1e-3,
            "algorithm": algorithm,
            "order": ["controller", "plant", "adder"],
        },
        "components": {
            "plant": {"fmu": str(plant_fmu)},
            "controller": {"fmu": str(controller_fmu)},
            "adder": {"fmu": str(adder_fmu)},
        },
        "connections": [*loop, "plant.q1 -> adder.real_a", "plant.q2 -> adder.real_b"],
        "record": {"variables": ["plant.q1", "plant.q2", "adder.*"]},
    }


def test_third_party_fmu_in_the_gauss_seidel_loop(
    plant_fmu: Path, controller_fmu: Path, adder_fmu: Path, tmp_path: Path
) -> None:
    r = run_system(arm_with_adder(plant_fmu, controller_fmu, adder_fmu, "gauss-seidel"), tmp_path / "gs")
    np.testing.assert_array_equal(r["time"], np.arange(N_STEPS + 1) * 1e-3)  # t_k = k h exactly
    # a row holds the values as the exchange of step k used them: each connected input equals its source
    np.testing.assert_array_equal(r["adder.real_a"], r["plant.q1"])
    np.testing.assert_array_equal(r["adder.real_b"], r["plant.q2"])
    # the adder feeds nobody and declares no feedthrough: recorded before its doStep(t_k), it shows the
    # sum it formed in doStep(t_k-1) from the inputs of step k-1 (one float addition in its backend:
    # exactly equal)
    q_sum = r["plant.q1"] + r["plant.q2"]
    np.testing.assert_array_equal(r["adder.real_c"][1:], q_sum[:-1])
    assert np.ptp(q_sum) > 1e-3  # the arm moved: the comparison is not of constants
    # the unconnected inputs kept their start values (0, false): so do the outputs formed from them
    np.testing.assert_array_equal(r["adder.integer_c"], 0)
    np.testing.assert_array_equal(r["adder.boolean_c"], 0)
    # the plant now feeds an instance later in the order, so it is recorded after its doStep(t_k), with
    # the outputs the adder used: q(t_k+1). The loop itself is untouched: the arm alone, recorded before
    # its step, shows the same trajectory one row earlier (same FMUs, same float operations: exact)
    alone = arm_with_adder(plant_fmu, controller_fmu, adder_fmu, "gauss-seidel")
    alone["components"].pop("adder")
    alone["connections"] = alone["connections"][:-2]
    alone["experiment"]["order"] = ["controller", "plant"]
    alone["record"] = {"variables": ["plant.q1", "plant.q2"]}
    arm = run_system(alone, tmp_path / "alone")
    np.testing.assert_array_equal(r["plant.q1"][:-1], arm["plant.q1"][1:])


def test_third_party_fmu_under_jacobi_lags_one_step(
    plant_fmu: Path, controller_fmu: Path, adder_fmu: Path, tmp_path: Path
) -> None:
    r = run_system(arm_with_adder(plant_fmu, controller_fmu, adder_fmu, "jacobi"), tmp_path)
    np.testing.assert_array_equal(r["adder.real_a"], r["plant.q1"])  # connected input = its source
    q_sum = r["plant.q1"] + r["plant.q2"]
    # Jacobi: every FMU steps on the outputs at t_k, every row holds the outputs at t_k: the adder's sum
    # at t_k+1 is the plant's at t_k (exactly: the same addition)
    np.testing.assert_array_equal(r["adder.real_c"][1:], q_sum[:-1])
