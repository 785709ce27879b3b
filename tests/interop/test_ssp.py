"""SSP 1.0 export and import (:mod:`orchestrator.ssp`): structure, round trip, our master on an SSP, errors.

That libcosim and Ecos run the exported archive is tested in ``test_cosim_hosts.py``.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.ssp import NAMESPACES, PARAMETER_SET, SSD_NAME, SSPError, load_ssp
from softarm.orchestrator.study.ssp import export_ssp
from softarm.orchestrator.system import apply_overrides, replace_fmu, system_from_dict, system_to_dict

pytestmark = pytest.mark.interop

SSD, SSC, SSV = (f"{{{NAMESPACES[p]}}}" for p in ("ssd", "ssc", "ssv"))


def with_fmus_of(loaded, original):
    """``loaded`` with the original FMU paths (load_ssp points at the archive's extracted copies)."""
    for comp in original.components:
        loaded = replace_fmu(loaded, comp.name, comp.fmu)
    return loaded


def read_ssd(path: Path) -> tuple[str, ET.Element]:
    with zipfile.ZipFile(path) as archive:
        text = archive.read(SSD_NAME).decode("utf-8")
    return text, ET.fromstring(text)


def test_round_trip_gives_the_same_system(scenario, tmp_path) -> None:
    original = apply_overrides(scenario("constant-stiffness"), ["plant.m2=0.9", "experiment.record_every=5"])
    ssp = export_ssp(original, tmp_path / "b.ssp", delay_compensation=None)
    loaded = load_ssp(ssp, extract_dir=tmp_path / "x")
    assert with_fmus_of(loaded, original) == original
    for comp in original.components:  # the archive carries the very FMU files
        assert Path(loaded.component(comp.name).fmu).read_bytes() == Path(comp.fmu).read_bytes()
    assert loaded.component("controller").parameters == {"Sd1_switches": 0, "Sd2_switches": 0}
    assert type(loaded.component("controller").parameters["Sd1_switches"]) is int  # written as ssv:Integer


def test_default_export_is_set_up_for_jacobi_hosts(scenario, tmp_path) -> None:
    original = scenario("default")
    loaded = load_ssp(export_ssp(original, tmp_path / "a.ssp"), extract_dir=tmp_path / "x")
    expected = system_to_dict(original)
    expected["experiment"]["algorithm"] = "jacobi"  # libcosim and Ecos are Jacobi masters (delay compensated)
    expected["components"]["controller"]["parameters"]["delay_compensation"] = "model"
    assert with_fmus_of(loaded, original) == system_from_dict(expected)


def test_system_structure_description(scenario, plant_fmu, controller_fmu, tmp_path) -> None:
    system = apply_overrides(scenario("default"), ["plant.m2=0.9", "controller.nu_clamp=false"])
    ssp = export_ssp(system, tmp_path / "a.ssp")
    text, root = read_ssd(ssp)
    # literal prefixes: Ecos and libcosim match element names textually
    for literal in ("<ssd:SystemStructureDescription", "<ssd:Component", "<ssc:Real", "<ssv:ParameterSet"):
        assert literal in text
    assert root.tag == f"{SSD}SystemStructureDescription" and root.get("version") == "1.0"
    assert sorted(zipfile.ZipFile(ssp).namelist()) == sorted(
        [SSD_NAME, "resources/SoftArmPlant.fmu", "resources/SoftArmController.fmu"]
    )

    components = {c.get("name"): c for c in root.iter(f"{SSD}Component")}
    for name, fmu in (("plant", plant_fmu), ("controller", controller_fmu)):
        comp = components[name]
        assert comp.get("source") == f"resources/{fmu.name}"
        assert comp.get("type") == "application/x-fmu-sharedlibrary"
        connectors = {c.get("name"): c for c in comp.iter(f"{SSD}Connector")}
        for v in fmpy.read_model_description(str(fmu)).modelVariables:
            if v.causality not in ("input", "output"):
                continue
            conn = connectors[v.name]
            assert conn.get("kind") == v.causality
            typed = conn.find(f"{SSC}{v.type}")
            assert typed is not None, v.name
            assert typed.get("unit") == (v.unit if v.type == "Real" else None), v.name

    def parameters(comp: ET.Element) -> dict[str, tuple[str, str]]:
        sets = comp.findall(f".//{SSD}ParameterValues/{SSV}ParameterSet")
        assert [(s.get("name"), s.get("version")) for s in sets] == [(PARAMETER_SET, "1.0")]
        return {
            p.get("name"): (p[0].tag.split("}")[1], p[0].get("value"))
            for p in sets[0].iter(f"{SSV}Parameter")
        }

    assert parameters(components["plant"]) == {"m2": ("Real", "0.9")}
    assert parameters(components["controller"]) == {
        "nu_clamp": ("Boolean", "false"),
        "delay_compensation": ("String", "model"),
    }
    bound = {c.get("name"): c.get("kind") for c in components["controller"].iter(f"{SSD}Connector")}
    assert bound["delay_compensation"] == bound["nu_clamp"] == "parameter"  # bound parameters are declared

    connections = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in root.iter(f"{SSD}Connection")
    ]
    assert connections == [(c.source, c.source_var, c.target, c.target_var) for c in system.connections]
    units = {u.get("name"): u.find(f"{SSC}BaseUnit").attrib for u in root.iter(f"{SSC}Unit")}
    assert units["rad"] == {"rad": "1"} and units["Pa"] == {"kg": "1", "m": "-1", "s": "-2"}
    assert units["N.m/rad"] == {"kg": "1", "m": "2", "s": "-2", "rad": "-1"}
    experiment = root.find(f"{SSD}DefaultExperiment")
    assert (float(experiment.get("startTime")), float(experiment.get("stopTime"))) == (0.0, 40.0)
    fixed = experiment.find(f".//{{{NAMESPACES['osp']}}}FixedStepAlgorithm")
    assert float(fixed.get("baseStepSize")) == 1e-3


def test_our_master_runs_an_ssp_like_the_scenario(scenario, tmp_path) -> None:
    original = apply_overrides(scenario("default"), ["experiment.stop=0.2"])
    ssp = export_ssp(original, tmp_path / "a.ssp", delay_compensation=None)
    loaded = load_ssp(ssp, extract_dir=tmp_path / "x")  # what `softarm run a.ssp` does
    a, b = simulate(original), simulate(loaded)
    assert a.columns == b.columns
    np.testing.assert_array_equal(a.data, b.data)  # same FMU files, same set-up: the same run


def test_renames_round_trip(scenario, tmp_path) -> None:
    data = system_to_dict(scenario("default"))
    data["components"]["plant"]["rename"] = {"q1": "q1", "S2": "S2"}  # contract name -> FMU name
    original = system_from_dict(data)
    loaded = load_ssp(
        export_ssp(original, tmp_path / "a.ssp", delay_compensation=None), extract_dir=tmp_path / "x"
    )
    assert with_fmus_of(loaded, original) == original


def test_export_refuses_what_the_fmu_does_not_have(scenario, tmp_path) -> None:
    system = scenario("default")
    with pytest.raises(
        SSPError, match=r"components\.plant\.parameters\.mass: the FMU has no variable 'mass'"
    ):
        export_ssp(apply_overrides(system, ["plant.mass=1.0"]), tmp_path / "a.ssp")
    with pytest.raises(SSPError, match="needs a finite number"):
        export_ssp(apply_overrides(system, ["plant.m1='heavy'"]), tmp_path / "a.ssp")
    bare = dataclasses.replace(system.components[0], fmu=None)
    with pytest.raises(SSPError, match="has no FMU file"):
        export_ssp(dataclasses.replace(system, components=(bare, *system.components[1:])), tmp_path / "a.ssp")
    assert not (tmp_path / "a.ssp").exists()


def test_load_refuses_broken_archives(scenario, tmp_path) -> None:
    (tmp_path / "not.ssp").write_text("plain text")
    with pytest.raises(SSPError, match="not an SSP archive"):
        load_ssp(tmp_path / "not.ssp")
    good = export_ssp(scenario("default"), tmp_path / "a.ssp")
    _, root = read_ssd(good)
    for node in root.iter(f"{SSD}Annotations"):  # drop the OSP step (and our annotation)
        node.clear()
    nostep = tmp_path / "nostep.ssp"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(nostep, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, ET.tostring(root) if item.filename == SSD_NAME else src.read(item))
    with pytest.raises(SSPError, match="no fixed step"):
        load_ssp(nostep, extract_dir=tmp_path / "y")
    assert load_ssp(nostep, extract_dir=tmp_path / "z", step=1e-3).experiment.step == 1e-3
    evil = tmp_path / "evil.ssp"
    with zipfile.ZipFile(evil, "w") as archive:
        archive.writestr("../outside.txt", "x")
    with pytest.raises(SSPError, match="unsafe entry"):
        load_ssp(evil, extract_dir=tmp_path / "w")
