"""The worked example of docs/guide/connections.md, end to end: a plant from another implementation (ArmSim,
plain C, its
own names, pressures in bar, angles in degrees, stiffness in N.m/deg, the elbow counted clockwise) runs
the default study through renames, unit conversions and a ``factor = -1``, and passes AC1-AC10."""

from __future__ import annotations

import json
import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from softarm.orchestrator.results import read_results
from softarm.orchestrator.study.contract import check_fmu
from softarm.orchestrator.study.runs import read_exchange, verify

pytestmark = pytest.mark.interop

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "foreign_plant"
DEG = 0.017453292519943295  # ArmSim's BaseUnit factor of deg (pi/180 rounded to float64)
RENAME = {
    "P1a": "p_shoulder_flexor",
    "P1b": "p_shoulder_extensor",
    "P2a": "p_elbow_flexor",
    "P2b": "p_elbow_extensor",
    "q1": "shoulder_angle",
    "q2": "elbow_angle_cw",
    "q1dot": "shoulder_speed",
    "q2dot": "elbow_speed_cw",
    "S1": "shoulder_stiffness",
    "S2": "elbow_stiffness",
}


def test_armsim_is_a_valid_fmu_whose_units_the_contract_check_converts(armsim_fmu: Path) -> None:
    assert validate_fmu(str(armsim_fmu)) == []
    report = check_fmu(armsim_fmu, "plant", RENAME)
    assert report.ok, report.format()
    converted = [n for n in report.notes if "converts it on the connection" in n]
    assert len(converted) == 10, report.format()  # 4 pressures, 4 angles/rates, 2 stiffnesses
    assert any(n.startswith("P1a (FMU 'p_shoulder_flexor'): unit 'bar' is 100000 x Pa") for n in converted)
    assert any("('N.m/deg' -> 'N.m/rad': y = 57.2957795131 * x)" in n for n in converted)


def test_armsim_is_the_spec_plant_in_other_units(armsim_fmu: Path, plant_fmu: Path) -> None:
    """Same constant pressures (bar there, Pa here): the same motion, shown in degrees, elbow clockwise."""
    pressures = {"P1a": 2.0e5, "P1b": 1.5e5, "P2a": 2.2e5, "P2b": 1.0e5}
    # ArmSim starts on the study's reference trajectory, as the default scenario sets our plant up
    on_trajectory = {"q1dot_0": 0.4 * math.pi, "q2dot_0": 0.45 * 1.4 * math.pi * math.cos(math.pi / 3)}
    ours = fmpy.simulate_fmu(
        str(plant_fmu), stop_time=0.5, output_interval=1e-3, start_values={**pressures, **on_trajectory}
    )
    theirs = fmpy.simulate_fmu(
        str(armsim_fmu),
        stop_time=0.5,
        output_interval=1e-3,
        start_values={RENAME[k]: v / 1e5 for k, v in pressures.items()},
    )
    # two independent implementations of the same RK4 step: equal up to the rounding of their
    # different operation orders (1e-12 rad over 500 steps; an error in the model would be >= 1e-4)
    np.testing.assert_allclose(theirs["shoulder_angle"] * DEG, ours["q1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(-theirs["elbow_angle_cw"] * DEG, ours["q2"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(-theirs["elbow_speed_cw"] * DEG, ours["q2dot"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(theirs["elbow_stiffness"] / DEG, ours["S2"], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_worked_example_passes_ac1_to_ac10(worked_example, tmp_path: Path, write_study) -> None:
    out = tmp_path / "run"
    run_b = worked_example("controller.Sd1_switches=0", "controller.Sd2_switches=0")
    status, lines = write_study(
        out, [(worked_example(), "scenario.toml", ""), (run_b, "scenario.toml", "constant-stiffness")]
    )
    assert status == 0, lines
    checks = verify(out)
    assert [c.id for c in checks] == [f"AC{i}" for i in range(1, 11)]
    failed = [f"{c.id}: {c.values} ({c.threshold})" for c in checks if not c.passed]
    assert not failed, failed

    # each side in its own unit: the plant's output in deg (clockwise), the controller's input in rad
    res = read_results(out)  # as written: results.csv round-trips every value exactly
    assert res.unit("plant.q2") == "deg" and res.unit("controller.q2") == "rad"
    assert res.unit("plant.P1a") == "bar" and res.unit("controller.P1a") == "Pa"
    # the master computes factor * x + 0.0 in float64: exactly these products
    np.testing.assert_array_equal(res["controller.q2"], res["plant.q2"] * -DEG)
    np.testing.assert_array_equal(res["plant.P1a"], res["controller.P1a"] * 1e-5)
    units = json.loads((out / "units.json").read_text())
    assert units["conversions"]["controller.q2"] == {
        "unit": "rad", "from": "plant.q2", "from_unit": "deg", "factor": -DEG, "offset": 0.0
    }  # fmt: skip
    assert units["conversions"]["plant.P2b"]["factor"] == 1e-5
    # the exchange format stays SI: q2 counter-clockwise in rad, pressures in Pa
    exchange = read_exchange(out)
    np.testing.assert_array_equal(exchange["q2"], res["controller.q2"])
    np.testing.assert_array_equal(exchange["P1a"], res["controller.P1a"])
    meta = json.loads((out / "metadata.json").read_text())
    assert len(meta["conversions"]) == 10


def test_the_commands_show_the_conversions(
    armsim_fmu: Path, controller_fmu: Path, tmp_path: Path, capsys
) -> None:
    from softarm.orchestrator.study.app.cli import main

    text = (EXAMPLE / "scenario.toml").read_text(encoding="utf-8")
    text = text.replace('fmu = "ArmSim.fmu"', f'fmu = "{armsim_fmu}"')
    text = text.replace('"{fmus}/SoftArmController.fmu"', f'"{controller_fmu}"')
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(text, encoding="utf-8")

    renames = [f"--rename={k}={v}" for k, v in RENAME.items()]
    assert main(["check", str(armsim_fmu), "--role", "plant", *renames]) == 0
    out = capsys.readouterr().out
    assert "0 error(s), 4 warning(s), 10 note(s)" in out
    assert "note: q2 (FMU 'elbow_angle_cw'): unit 'deg' is 0.0174533 x rad" in out

    assert main(["run", str(scenario), "--out", str(tmp_path / "run"), "--set", "experiment.stop=0.01",
                 "--no-figures"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "10 connection(s) converted:" in err
    assert "plant.q2 [deg] -> controller.q2 [rad]: y = -0.0174532925199 * x" in err
    assert "controller.P1a [Pa] -> plant.P1a [bar]: y = 1e-05 * x" in err

    assert main(["export-ssp", str(scenario), str(tmp_path / "x.ssp")]) == 0
    err = capsys.readouterr().err
    assert "warning: 10 connection(s) convert units or transform values" in err
    assert "fmpy.ssp.simulate_ssp ignores it" in err
    assert "  plant.q2 -> controller.q2: y = -0.0174532925199 * x" in err
