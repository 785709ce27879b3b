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
from softarm.orchestrator.ssp import (
    NAMESPACES,
    PARAMETER_SET,
    SSD_NAME,
    SSPError,
    SSPSchemaWarning,
    load_ssp,
)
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
        fed = {c.target_var for c in system.connections if c.target == name}
        for v in fmpy.read_model_description(str(fmu)).modelVariables:
            if v.causality == "input" and v.name not in fed:
                # nothing feeds it: no connector, so that fmpy's simulate_ssp leaves its start value
                assert v.name not in connectors, v.name
                continue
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

    assert parameters(components["plant"]) == {
        "m2": ("Real", "0.9"),
        "q1dot_0": ("Real", "1.2566370614359172"),  # the scenario starts on the trajectory
        "q2dot_0": ("Real", "0.9896016858807851"),
    }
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
    # emptied ssd:Annotations break the schema (one ssc:Annotation at least): read with a warning
    with pytest.warns(SSPSchemaWarning, match="element ssd:Annotations"):
        with pytest.raises(SSPError, match="no fixed step"):
            load_ssp(nostep, extract_dir=tmp_path / "y")
        assert load_ssp(nostep, extract_dir=tmp_path / "z", step=1e-3).experiment.step == 1e-3
    evil = tmp_path / "evil.ssp"
    with zipfile.ZipFile(evil, "w") as archive:
        archive.writestr("../outside.txt", "x")
    with pytest.raises(SSPError, match="unsafe entry"):
        load_ssp(evil, extract_dir=tmp_path / "w")


# ------------------------------------------------------------------------------ SSP 1.0 schema validity


def rewritten(src: Path, dst: Path, root: ET.Element) -> Path:
    """A copy of the archive ``src`` with its SSD replaced by ``root`` (or by the bytes ``root``)."""
    for prefix, uri in NAMESPACES.items():  # the literal prefixes, as the writer uses them
        ET.register_namespace(prefix, uri)
    ssd = root if isinstance(root, bytes) else ET.tostring(root, xml_declaration=True)
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for item in a.infolist():
            b.writestr(item, ssd if item.filename == SSD_NAME else a.read(item))
    return dst


def with_everything(system):
    """``system`` with a rename, a transformed connection and a unit-suppressed one (every softarm
    annotation the writer has), and a recorded-variable list of two entries."""
    data = system_to_dict(system)
    data["components"]["plant"]["rename"] = {"q1": "q1", "S2": "S2"}
    data["connections"][0] = {"from": "plant.q1", "to": "controller.q1", "factor": 1.0, "offset": 0.0}
    data["connections"][1] = {"from": "plant.q2", "to": "controller.q2", "suppress_unit_conversion": True}
    data["record"] = {"variables": ["plant.q1", "controller.*"]}
    return system_from_dict(data)


@pytest.mark.parametrize("name", ["default", "constant-stiffness", "disturbance"])
def test_every_shipped_scenario_exports_a_schema_valid_ssp(scenario, name, tmp_path) -> None:
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd
    from softarm.orchestrator.ssp import schema_issues

    if name == "disturbance":
        from softarm.fmus.build import build_fmu, fmu_spec

        build_fmu(fmu_spec("TorquePulse"), Path(scenario("default").component("plant").fmu).parent)
    for i, system in enumerate((scenario(name), with_everything(scenario(name)))):
        ssp = export_ssp(system, tmp_path / f"{name}-{i}.ssp")
        fmpy_read_ssd(str(ssp), validate=True)  # raises on any schema error (fmpy's SSP 1.0 XSDs)
        with zipfile.ZipFile(ssp) as archive:
            assert schema_issues(archive.read(SSD_NAME)) == []
        # the annotations still carry what the round trip needs
        loaded = load_ssp(ssp, extract_dir=tmp_path / f"x-{name}-{i}")  # never over the other's files
        assert loaded.record == system.record
        assert loaded.component("plant").rename == system.component("plant").rename


def test_schema_issues_name_line_and_element(scenario, tmp_path) -> None:
    from softarm.orchestrator.ssp import schema_issues

    ssp = export_ssp(scenario("default"), tmp_path / "a.ssp")
    text, _ = read_ssd(ssp)
    broken = text.replace("<ssd:DefaultExperiment", "<ssd:Bogus />\n  <ssd:DefaultExperiment", 1)
    line = broken.splitlines().index("  <ssd:Bogus />") + 1
    (issue,) = schema_issues(broken.encode())
    assert (issue.line, issue.element) == (line, "ssd:Bogus")
    assert str(issue).startswith(f"line {line}, element ssd:Bogus: ")
    with pytest.raises(SSPError, match=r"not well-formed XML.*line 1"):
        schema_issues(b"<ssd:System")


def older_layout(root: ET.Element) -> ET.Element:
    """The SSD as softarm wrote it before: several elements in one softarm ``ssc:Annotation``."""
    ours = f"{{{NAMESPACES['softarm']}}}"
    for annotation in root.iter(f"{SSC}Annotation"):
        for wrapper in list(annotation):
            children = [c for c in wrapper if c.tag in (f"{ours}Record", f"{ours}Rename")]
            for child in children:
                wrapper.remove(child)
                annotation.append(child)
            if wrapper.tag == f"{ours}Renames":
                annotation.remove(wrapper)
    return root


def test_an_older_non_conforming_ssp_is_read_with_a_warning(scenario, tmp_path) -> None:
    system = with_everything(scenario("default"))
    good = export_ssp(system, tmp_path / "a.ssp", delay_compensation=None)
    _, root = read_ssd(good)
    old = rewritten(good, tmp_path / "old.ssp", older_layout(root))
    with pytest.warns(SSPSchemaWarning) as caught:
        loaded = load_ssp(old, extract_dir=tmp_path / "x")
    (message,) = {str(w.message) for w in caught}
    assert "does not conform to the SSP 1.0 schema" in message and "read anyway" in message
    assert "element softarm:Record" in message or "element softarm:Rename" in message
    assert f"{old}" in message and "line " in message
    assert with_fmus_of(loaded, system) == system  # nothing lost
    # a valid archive reads without a warning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", SSPSchemaWarning)
        load_ssp(good, extract_dir=tmp_path / "y")


def test_the_command_prints_one_line_per_problem_never_a_traceback(
    scenario, tmp_path, capsys, monkeypatch
) -> None:
    from softarm.orchestrator.study.app.cli import main

    good = export_ssp(scenario("default"), tmp_path / "a.ssp")
    _, root = read_ssd(good)
    old = rewritten(good, tmp_path / "old.ssp", older_layout(root))
    args = ["--out", str(tmp_path / "run"), "--no-companion", "--no-figures", "--jobs", "1"]
    assert main(["run", str(old), *args, "--set", "experiment.stop=0.002"]) == 0
    err = capsys.readouterr().err
    warning = [line for line in err.splitlines() if "SSP 1.0 schema" in line]
    assert len(warning) == 1 and warning[0].startswith("softarm run: warning: ")
    assert "Traceback" not in err
    # not well-formed XML: refused with its line and column, one line, no traceback
    bad = rewritten(good, tmp_path / "bad.ssp", b"<root>\n<oops")
    monkeypatch.delenv("SOFTARM_TRACEBACK", raising=False)
    assert main(["run", str(bad), *args]) != 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "line 2" in err and SSD_NAME in err


# ------------------------------------------------------------------------ fmpy's own SSP master


def fmpy_parameter_set(ssp: Path):
    """The archive's parameter bindings as the one set fmpy's simulate_ssp applies (docs/guide/ssp.md):
    names ``<component>.<variable>``, values as fmpy's ``set_value`` takes them, String ones left out
    (fmpy cannot set them)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    pset = ParameterSet(name="softarm", parameters=[])
    for component in find_components(fmpy_read_ssd(str(ssp)).system):
        for binding in component.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    if p.type == "String":
                        continue
                    value = p.value == "true" if p.type == "Boolean" else p.value
                    pset.parameters.append(
                        Parameter(name=f"{component.name}.{p.name}", type=p.type, value=value)
                    )
    return pset


def fmpy_exchange(result: np.ndarray, system, h: float) -> np.ndarray:
    """fmpy's result of the arm loop as the exchange table (row k at t_k = k h).

    fmpy records, per step from t_j, the connectors after the step and the transfer: the plant's state
    at t_j+1 and the controller's sample j. So q_k is fmpy's row k-1, and q_0 the plant's initial state
    (its parameters, which fmpy set from the parameter set); the controller's columns are row k as is.
    """
    from softarm.orchestrator.results import Results
    from softarm.orchestrator.study.runs import exchange_from_results

    plant = system.component("plant")
    start = {v.name: v.start for v in fmpy.read_model_description(str(plant.fmu)).modelVariables}
    initial = {
        v: float(plant.parameters.get(f"{v}_0", start[f"{v}_0"])) for v in ("q1", "q2", "q1dot", "q2dot")
    }
    n = len(result) - 1
    columns = {
        f"controller.{v}": np.concatenate([[x0], result[f"plant.{v}"][:n]]) for v, x0 in initial.items()
    }
    for name in ("q1d", "q2d", "Sd1", "Sd2", "P1a", "P1b", "P2a", "P2b", *(f"pihat{j}" for j in range(1, 9))):
        columns[f"controller.{name}"] = result[f"controller.{name}"][: n + 1].astype(float)
    names = sorted(columns)
    data = np.column_stack([np.arange(n + 1) * h, *(columns[c] for c in names)])
    return exchange_from_results(Results(("time", *names), ("s", *(None for _ in names)), data), system)


@pytest.mark.slow
def test_fmpy_simulate_ssp_runs_the_default_export_to_its_end_and_passes_the_checks(scenario, tmp_path):
    """fmpy.ssp.simulate_ssp runs the archive `softarm export-ssp default` writes for its 40 s, given the
    SSD's stop time and step (it ignores ssd:DefaultExperiment) and its parameter bindings as a set (it
    applies no inline binding of its own), and the run passes the acceptance checks that apply to one run.

    fmpy starts every connection at 0.0: the controller's first step takes its inputs' start values (the
    plant's initial state) and the plant's first millisecond runs at 0 Pa. fmpy cannot set the String
    parameter delay_compensation, so the controller runs without it in fmpy's Jacobi loop."""
    from fmpy.ssp.simulation import simulate_ssp
    from softarm.orchestrator.study.acceptance import format_results, run_checks
    from softarm.orchestrator.study.runs import controller_parameters

    system = scenario("default")
    ssp = export_ssp(system, tmp_path / "a.ssp")
    h, stop = system.experiment.step, system.experiment.stop
    result = simulate_ssp(str(ssp), stop_time=stop, step_size=h, parameter_set=fmpy_parameter_set(ssp))
    # fmpy steps while t < stop with t += h, and the sum of 40 000 steps of 1 ms is 39.99999999999748 s:
    # it takes a 40 001st step from there, which holds the controller's sample at 40 s
    n = round(stop / h)
    assert len(result) == n + 1 and result["time"][-1] == pytest.approx(stop, abs=1e-9)
    exchange = fmpy_exchange(result, system, h)  # rows 0 ... n: t = 0 ... 40 s
    checks = run_checks(
        exchange,
        None,
        controller_parameters(system),
        n_nu_clamped=int(result["controller.n_nu_clamped"][-1]),
        n_saturated=int(result["controller.n_saturated"][-1]),
    )
    by_id = {c.id: c for c in checks}
    failed = [c for c in checks if c.id != "AC7" and not c.passed]
    assert not failed, format_results(checks)
    assert by_id["AC7"].verdict == "N/A"  # one run: no run B to compare with
    # the plain call, as a user first tries it: fmpy's own 1 s in steps of 0.01 s (ten controller
    # samples each), the FMUs' defaults, runs to its end too
    plain = simulate_ssp(str(ssp))
    assert len(plain) == 100 and plain["time"][-1] == pytest.approx(0.99, abs=1e-9)


def test_fmpy_feeds_no_input_the_export_leaves_unconnected(scenario, tmp_path) -> None:
    """fmpy's simulate_ssp matches each input connector to a connection, and one without takes the
    previous connector's source (a loop variable left over): with a connector, the plant's tau_ext1
    would get the controller's P2b in Pa. The export declares no connector for such an input."""
    from fmpy.ssp.ssd import find_components, get_connections
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    ssp = export_ssp(scenario("default"), tmp_path / "a.ssp")
    ssd = fmpy_read_ssd(str(ssp))
    pairs = {(b.parent.name, b.name): (a.parent.name, a.name) for a, b in get_connections(ssd.system)}
    wired = {(c.target, c.target_var): (c.source, c.source_var) for c in scenario("default").connections}
    assert pairs == wired
    inputs = {
        (c.name, x.name) for c in find_components(ssd.system) for x in c.connectors if x.kind == "input"
    }
    assert inputs == set(wired)
