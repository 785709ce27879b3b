"""The master with the FMI 3.0 native FMUs: their runs give the FMI 2.0 native FMUs' numbers bit for bit.

The FMI 3.0 FMUs (``...Native3.fmu``) are built from the same C model files as the FMI 2.0 ones, and the
master drives them through :class:`~orchestrator.fmi3.FMI3Slave`: the plant as plain co-simulation, the
controller in Event Mode at each tick of its 1 ms clock (its pressures computed from the inputs of that
communication point, as the FMI 2.0 controller computes them in its ``fmi2DoStep``). The exchange tables
of the FMI 2.0 pair, the FMI 3.0 pair and the mixed pair (FMI 3.0 controller, FMI 2.0 plant) are equal
bit for bit (``np.array_equal``), which is inside the SPEC's 1e-12 rad in q and 1e-9 relative elsewhere
(:func:`assert_same_exchange`, checked too). The whole 40 s default study is compared once, for the FMI
3.0 pair; the other runs are shorter.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

FMI2 = {"plant": "SoftArmPlantNative", "controller": "SoftArmControllerNative", "pulse": "TorquePulseNative"}
FMI3 = {role: f"{name}3" for role, name in FMI2.items()}


@pytest.fixture(scope="module")
def swap(fmu_dir: Path, native_fmus: dict[str, Path], native3_fmus: dict[str, Path]):
    """``swap(system, {role: model})``: the system with those components' FMUs replaced (same folder)."""
    from softarm.orchestrator.system import replace_fmu

    def swapped(system, models: dict[str, str]):
        for comp in system.components:
            if comp.name in models:
                path = fmu_dir / f"{models[comp.name]}.fmu"
                assert path.is_file(), path
                system = replace_fmu(system, comp.name, path)
        return system

    return swapped


def scenario(fmu_dir: Path, name: str, *overrides: str):
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario(name, fmu_dir)
    return apply_overrides(system, list(overrides))


def assert_identical(a, b, system, same_exchange) -> None:
    """The two runs' exchange tables and every recorded column are equal bit for bit (and so within the
    SPEC's tolerances)."""
    from softarm.orchestrator.study.runs import exchange_from_results

    assert a.error is None and b.error is None, (a.error, b.error)
    ta, tb = exchange_from_results(a, system), exchange_from_results(b, system)
    same_exchange(ta, tb)
    assert np.array_equal(ta, tb)
    assert a.columns == b.columns
    for name in a.columns:
        assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), name


def test_the_default_study_with_the_fmi3_pair_is_the_fmi2_pairs(fmu_dir, swap, same_exchange) -> None:
    from softarm.orchestrator.master import simulate

    system = scenario(fmu_dir, "default")  # the whole 40 s study
    assert system.experiment.stop == 40.0
    fmi2 = simulate(swap(system, FMI2), validate=False)
    fmi3 = simulate(swap(system, FMI3), validate=False)
    assert_identical(fmi2, fmi3, system, same_exchange)
    assert np.ptp(np.asarray(fmi3["plant.q1"])) > 0.1  # the arm moved: not a comparison of constants


def test_the_fmi3_controller_beside_the_fmi2_plant(fmu_dir, swap, same_exchange) -> None:
    from softarm.orchestrator.fmi3 import FMI3Slave
    from softarm.orchestrator.master import simulate

    system = scenario(fmu_dir, "default", "experiment.stop=10.0")
    mixed = swap(system, {"plant": FMI2["plant"], "controller": FMI3["controller"]})
    controller = FMI3Slave(fmu_dir / f"{FMI3['controller']}.fmu", "controller")
    assert controller.event_mode  # it declares its clock: Event Mode at the ticks
    assert_identical(
        simulate(swap(system, FMI2), validate=False),
        simulate(mixed, {"controller": controller}, validate=False),
        system,
        same_exchange,
    )


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        pytest.param("constant-stiffness", ["experiment.stop=3.0"], id="constant-stiffness"),
        pytest.param(
            "disturbance", ["experiment.stop=2.0", "pulse.start=1.0", "pulse.duration=0.05"], id="disturbance"
        ),
        pytest.param(
            "default",
            ["experiment.stop=3.0", "experiment.algorithm=jacobi", "controller.delay_compensation=model"],
            id="jacobi",
        ),
        # two samples per communication step: two ticks per step, the second between the points
        pytest.param("default", ["experiment.stop=3.0", "experiment.step=0.002"], id="step-2ms"),
    ],
)
def test_other_runs_with_the_fmi3_fmus(fmu_dir, swap, same_exchange, name, overrides) -> None:
    from softarm.orchestrator.master import simulate

    system = scenario(fmu_dir, name, *overrides)
    assert_identical(
        simulate(swap(system, FMI2), validate=False),
        simulate(swap(system, FMI3), validate=False),
        system,
        same_exchange,
    )


@pytest.mark.parametrize("step", ["0.001", "0.002"])
def test_the_controller_without_event_mode_gives_the_same_numbers(fmu_dir, swap, same_exchange, step) -> None:
    """A host that does not use Event Mode steps the controller as plain co-simulation (its ticks made
    inside fmi3DoStep): the same numbers, at one and at two samples per step."""
    from softarm.orchestrator.fmi3 import FMI3Slave
    from softarm.orchestrator.master import simulate

    system = swap(scenario(fmu_dir, "default", "experiment.stop=2.0", f"experiment.step={step}"), FMI3)
    plain = FMI3Slave(fmu_dir / f"{FMI3['controller']}.fmu", "controller", event_mode=False)
    assert_identical(
        simulate(system, validate=False),
        simulate(system, {"controller": plain}, validate=False),
        system,
        same_exchange,
    )


def test_softarm_run_and_check_take_the_fmi3_fmus(
    fmu_dir: Path, native_fmus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    from softarm.orchestrator.study.app.cli import main

    monkeypatch.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
    plant, controller = (fmu_dir / f"{FMI3[r]}.fmu" for r in ("plant", "controller"))
    assert main(["check", str(controller), "--role", "controller"]) == 0
    assert main(["check", str(plant), "--role", "plant"]) == 0
    out = capsys.readouterr().out
    assert "sample_clock: periodic input clock, every 0.001 s" in out  # the note on the clock
    runs = {}
    for label, fmus in (
        ("fmi3", (plant, controller)),
        ("fmi2", tuple(fmu_dir / f"{FMI2[r]}.fmu" for r in ("plant", "controller"))),
    ):
        folder = tmp_path / label
        argv = ["run", "default", "--plant", str(fmus[0]), "--controller", str(fmus[1]), "--out", str(folder)]
        assert (
            main([*argv, "--no-companion", "--no-figures", "--set", "experiment.stop=0.5", "--jobs", "1"])
            == 0
        )
        meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
        assert meta["status"] == "ok"
        runs[label] = (meta, np.load(folder / "exchange.npz"))
    meta3, table3 = runs["fmi3"]
    assert (
        meta3["fmus"]["controller"]["fmi_version"] == "3.0" and meta3["fmus"]["plant"]["fmi_version"] == "3.0"
    )
    table2 = runs["fmi2"][1]
    for key in table2.files:
        assert np.array_equal(table2[key], table3[key]), key


def test_the_ssp_export_with_fmi3_components_runs_in_our_importer(fmu_dir, swap, tmp_path: Path) -> None:
    """An SSP 1.0 archive with the FMI 3.0 pair: valid against the schema (the export checks it), read
    back with its FMI 3.0 FMUs, and run to the numbers of the same archive with the FMI 2.0 pair."""
    from softarm.orchestrator.interface import fmu_interface
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.ssp import load_ssp
    from softarm.orchestrator.study.ssp import export_ssp
    from softarm.orchestrator.system import apply_overrides

    system = scenario(fmu_dir, "default")
    runs = {}
    for label, models in (("fmi2", FMI2), ("fmi3", FMI3)):
        archive = export_ssp(swap(system, models), tmp_path / f"{label}.ssp")
        loaded = load_ssp(archive, extract_dir=tmp_path / label)
        versions = {c.name: fmu_interface(c.fmu).fmi_version for c in loaded.components}
        assert versions == dict.fromkeys(("plant", "controller"), "3.0" if label == "fmi3" else "2.0")
        assert loaded.experiment.algorithm == "jacobi"  # as exported for the Jacobi hosts
        runs[label] = simulate(apply_overrides(loaded, ["experiment.stop=3.0"]), validate=False)
    for name in runs["fmi2"].columns:
        assert np.array_equal(np.asarray(runs["fmi2"][name]), np.asarray(runs["fmi3"][name])), name


def test_qualifys_plant_rate_is_applied_whatever_the_stepper(fmu_dir, swap) -> None:
    """The robustness level's plant at twice the step: with FMI 2.0 FMUs only (which the master would
    step with its bare calls) the run equals the one with the FMI 3.0 controller (generic stepper), and
    differs from the nominal run (the rate is applied; it once was not)."""
    from softarm.orchestrator.study.qualify.sim import ClosedLoop, _closed_loop

    system = scenario(fmu_dir, "default", "experiment.stop=2.0")
    fmi2 = swap(system, FMI2)
    mixed = swap(system, {"plant": FMI2["plant"], "controller": FMI3["controller"]})
    doubled = _closed_loop(ClosedLoop(fmi2, plant_rate=2.0))
    assert not doubled.error
    assert np.array_equal(doubled.exchange, _closed_loop(ClosedLoop(mixed, plant_rate=2.0)).exchange)
    assert not np.array_equal(doubled.exchange, _closed_loop(ClosedLoop(fmi2)).exchange)


def test_the_python_api_takes_the_fmi3_fmus(
    fmu_dir: Path, native_fmus, monkeypatch: pytest.MonkeyPatch
) -> None:
    import softarm

    monkeypatch.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
    report = softarm.check(fmu_dir / f"{FMI3['controller']}.fmu", "controller")
    assert report.ok and any(n.startswith("sample_clock: periodic input clock") for n in report.notes)
    studies = {
        label: softarm.run(
            "default",
            plant=fmu_dir / f"{models['plant']}.fmu",
            controller=fmu_dir / f"{models['controller']}.fmu",
            set={"experiment.stop": 0.5},
        )
        for label, models in (("fmi2", FMI2), ("fmi3", FMI3))
    }
    assert studies["fmi3"].table.equals(studies["fmi2"].table)  # every column, bit for bit


def test_an_ssp_2_archive_of_the_fmi3_pair_is_read_too(fmu_dir, swap, tmp_path: Path) -> None:
    """What SSP 2.0 adds for FMI 3.0 components, as another tool would write it: ``version="2.0"``,
    ``ssc:Float64`` connectors, ``ssv:Float64`` parameter values, the clock as an ``ssc:Clock`` connector
    and clocked connectors naming it. Read with a warning (the schemas checked are SSP 1.0's), it runs to
    the numbers of our SSP 1.0 archive of the same pair."""
    import re
    import zipfile

    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.ssp import SSD_NAME, SSPSchemaWarning, load_ssp
    from softarm.orchestrator.study.ssp import export_ssp
    from softarm.orchestrator.system import apply_overrides

    ours = export_ssp(swap(scenario(fmu_dir, "default"), FMI3), tmp_path / "ssp1.ssp")
    with zipfile.ZipFile(ours) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    ssd = members[SSD_NAME].decode("utf-8")
    ssd = ssd.replace('version="1.0" name="softarm"', 'version="2.0" name="softarm"', 1)
    ssd = ssd.replace("<ssc:Real", "<ssc:Float64").replace("<ssv:Real", "<ssv:Float64")
    clocked = ("P1a", "P1b", "P2a", "P2b")  # a few of the controller's clocked outputs, marked as such
    for name in clocked:
        ssd, n = re.subn(
            rf'(<ssd:Connector name="{name}" kind="output">\s*<ssc:Float64 unit="Pa" />)',
            r'\1<ssd:Clock name="sample_clock" />',
            ssd,
        )
        assert n == 1, name  # the controller's output (the plant's P1a ... are kind="input")
    ssd, n = re.subn(
        r'(<ssd:Component name="controller"[^>]*>\s*<ssd:Connectors>)',
        r'\1<ssd:Connector name="sample_clock" kind="input">'
        r'<ssc:Clock intervalVariability="constant" intervalDecimal="0.001" /></ssd:Connector>',
        ssd,
    )
    assert n == 1
    members[SSD_NAME] = ssd.encode("utf-8")
    theirs = tmp_path / "ssp2.ssp"
    with zipfile.ZipFile(theirs, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    with pytest.warns(SSPSchemaWarning):
        two = load_ssp(theirs, extract_dir=tmp_path / "two")
    one = load_ssp(ours, extract_dir=tmp_path / "one")
    assert two.component("controller").parameters == one.component("controller").parameters
    runs = [simulate(apply_overrides(s, ["experiment.stop=1.0"]), validate=False) for s in (one, two)]
    for name in runs[0].columns:
        assert np.array_equal(np.asarray(runs[0][name]), np.asarray(runs[1][name])), name
