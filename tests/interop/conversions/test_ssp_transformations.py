"""SSP export/import of connections that convert units or transform values, and what libcosim and Ecos
do with them (:mod:`orchestrator.ssp`).

Finding (libcosimpy 0.0.6, ecospy 0.7): both hosts apply ``ssc:LinearTransformation`` (``factor * x +
offset``) on a Real connection and ignore units and ``suppressUnitConversion``. So the export writes the
whole map of each connection (explicit transformation composed with the unit conversion) into one
``ssc:LinearTransformation`` with ``suppressUnitConversion="true"``, and the worked example then runs in
both hosts as in our master.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.ssp import NAMESPACES, SSD_NAME, SSPError, load_ssp
from softarm.orchestrator.study.ssp import export_ssp
from softarm.orchestrator.system import apply_overrides, system_from_dict, system_to_dict

pytestmark = pytest.mark.interop

DEG = 0.017453292519943295
SSD, SSC = NAMESPACES["ssd"], NAMESPACES["ssc"]
STEPS = 300  # 0.3 s: enough to see every connection act; the hosts' full runs are in test_cosim_hosts.py
PLANT_OUT = ("shoulder_angle", "elbow_angle_cw", "shoulder_speed", "elbow_speed_cw", "shoulder_stiffness",
             "elbow_stiffness")  # fmt: skip
PLANT_IN = ("p_shoulder_flexor", "p_shoulder_extensor", "p_elbow_flexor", "p_elbow_extensor")
CTRL_IN = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
CTRL_OUT = ("P1a", "P1b", "P2a", "P2b")


def _comparable(system) -> dict:
    data = system_to_dict(system)
    for comp in data["components"].values():
        comp.pop("fmu", None)
    return data


def _connections(ssp: Path) -> dict[tuple[str, str], ET.Element]:
    with zipfile.ZipFile(ssp) as archive:
        root = ET.fromstring(archive.read(SSD_NAME))
    return {(c.get("startConnector"), c.get("endConnector")): c for c in root.iter(f"{{{SSD}}}Connection")}


def test_round_trip_gives_the_same_system(worked_example, tmp_path: Path) -> None:
    system = worked_example()
    loaded = load_ssp(export_ssp(system, tmp_path / "x.ssp", delay_compensation=None))
    assert _comparable(loaded) == _comparable(system)
    # a transformation with an offset and a suppressed conversion round-trip too
    data = system_to_dict(system)
    data["connections"][0] = {"from": "plant.q1", "to": "controller.q1", "factor": 2.0, "offset": -0.25}
    data["connections"][4] = {"from": "plant.S1", "to": "controller.S1", "factor": 57.29577951308232,
                              "offset": 0.0, "suppress_unit_conversion": True}  # fmt: skip
    odd = system_from_dict(data)
    loaded = load_ssp(export_ssp(odd, tmp_path / "y.ssp", delay_compensation=None))
    assert _comparable(loaded) == _comparable(odd)


def test_export_writes_the_whole_map_in_the_standards_element(worked_example, tmp_path: Path) -> None:
    lines: list[str] = []
    conns = _connections(export_ssp(worked_example(), tmp_path / "x.ssp", transformed=lines))
    assert len(lines) == 10
    expected = {
        ("shoulder_angle", "q1"): DEG,  # deg -> rad
        ("elbow_angle_cw", "q2"): -DEG,  # clockwise (factor -1), then deg -> rad
        ("elbow_speed_cw", "q2dot"): -DEG,
        ("shoulder_stiffness", "S1"): 1 / DEG,  # N.m/deg -> N.m/rad, as ArmSim's BaseUnit factor
        ("P1a", "p_shoulder_flexor"): 1e-5,  # Pa -> bar: 1 / 1e5
    }
    for key, factor in expected.items():
        node = conns[key]
        assert node.get("suppressUnitConversion") == "true"
        lt = node.find(f"{{{SSC}}}LinearTransformation")
        assert lt is not None, key
        # written with repr(float): the exact float64 the master uses
        assert float(lt.get("factor")) == factor and float(lt.get("offset")) == 0.0, key


def test_export_of_a_plain_system_writes_no_transformation(scenario, tmp_path: Path) -> None:
    lines: list[str] = []
    conns = _connections(export_ssp(scenario("default"), tmp_path / "d.ssp", transformed=lines))
    assert lines == []
    assert all(c.find(f"{{{SSC}}}LinearTransformation") is None for c in conns.values())
    assert all(c.get("suppressUnitConversion") is None for c in conns.values())


def _rewrite_ssd(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as archive:
        entries = {i.filename: archive.read(i.filename) for i in archive.infolist()}
    for prefix, uri in NAMESPACES.items():
        ET.register_namespace(prefix, uri)
    root = ET.fromstring(entries[SSD_NAME])
    edit(root)
    entries[SSD_NAME] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(dst, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    return dst


def _drop_softarm_connection_annotations(root: ET.Element) -> None:
    for conn in root.iter(f"{{{SSD}}}Connection"):
        for ann in conn.findall(f"{{{SSD}}}Annotations"):
            conn.remove(ann)


def test_ssp_from_another_tool_reads_the_transformation_as_the_whole_map(worked_example, tmp_path):
    """Without our annotation, ssc:LinearTransformation + suppressUnitConversion is the map itself."""
    system = worked_example("experiment.stop=0.05")
    ssp = export_ssp(system, tmp_path / "x.ssp", delay_compensation=None)
    foreign = load_ssp(_rewrite_ssd(ssp, tmp_path / "f.ssp", _drop_softarm_connection_annotations))
    q2 = next(c for c in foreign.connections if c.target_var == "q2")
    assert (q2.factor, q2.offset, q2.suppress_unit_conversion) == (-DEG, 0.0, True)
    a, b = simulate(system), simulate(foreign)
    np.testing.assert_array_equal(a.data, b.data)  # the same products: bit-identical rows


def test_linear_transformation_without_suppression_is_followed_by_the_unit_conversion(
    worked_example, tmp_path: Path
) -> None:
    system = worked_example("experiment.stop=0.05")
    ssp = export_ssp(system, tmp_path / "x.ssp", delay_compensation=None)

    def as_written_by_hand(root: ET.Element) -> None:
        _drop_softarm_connection_annotations(root)
        for conn in root.iter(f"{{{SSD}}}Connection"):  # keep only the sign of the clockwise signals
            lt = conn.find(f"{{{SSC}}}LinearTransformation")
            del conn.attrib["suppressUnitConversion"]
            if conn.get("startConnector").endswith("_cw"):
                lt.set("factor", "-1")
            else:
                conn.remove(lt)

    foreign = load_ssp(_rewrite_ssd(ssp, tmp_path / "h.ssp", as_written_by_hand))
    assert _comparable(foreign) == _comparable(system)  # exactly the scenario's TOML form


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda lt: lt.set("factor", "inf"), "factor='inf' is not finite"),
        (lambda lt: lt.set("factor", "x"), "factor='x' is not a number"),
        (lambda lt: lt.set("unit", "deg"), "with a unit attribute"),
        (lambda lt: setattr(lt, "tag", f"{{{SSC}}}BooleanMappingTransformation"), "is not supported"),
    ],
)
def test_import_refuses_transformations_it_cannot_apply(worked_example, tmp_path, edit, message) -> None:
    ssp = export_ssp(worked_example(), tmp_path / "x.ssp", delay_compensation=None)

    def broken(root: ET.Element) -> None:
        _drop_softarm_connection_annotations(root)
        conn = next(c for c in root.iter(f"{{{SSD}}}Connection") if c.get("endConnector") == "q2")
        edit(conn.find(f"{{{SSC}}}LinearTransformation"))

    with pytest.raises(SSPError, match=message):
        load_ssp(_rewrite_ssd(ssp, tmp_path / "b.ssp", broken))


def test_export_refuses_what_cannot_be_converted(worked_example, tmp_path: Path) -> None:
    system = worked_example()
    # the controller's stiffness input (N.m/rad) from the plant's elbow angle (deg): other base units
    conns = tuple(
        dataclasses.replace(c, source_var="q2", factor=1.0) if c.target_var == "S2" else c
        for c in system.connections
    )
    with pytest.raises(SSPError, match=r"'deg' \[rad1\] -> 'N.m/rad' \[kg1.m2.s-2.rad-1\]"):
        export_ssp(dataclasses.replace(system, connections=conns), tmp_path / "x.ssp")


@pytest.fixture(scope="module")
def host_runs(worked_example, ecos_ready, host_jobs, tmp_path_factory):
    """The exported worked example (set up for Jacobi hosts) in libcosim and Ecos, and in our master."""
    work = tmp_path_factory.mktemp("ssp_hosts")
    ssp = export_ssp(worked_example(), work / "armsim.ssp")
    record = {"plant": [*PLANT_OUT, *PLANT_IN], "controller": [*CTRL_IN, *CTRL_OUT]}
    for host in ("libcosim", "ecos"):
        host_jobs.start(
            f"{host}-armsim",
            {
                "host": host, "ssp": str(ssp), "fmus": {}, "parameters": [], "connections": [],
                "parameter_set": "softarm", "step": 1e-3, "n_steps": STEPS, "record": record,
                "out": str(work / f"{host}.npz"),
            },
        )  # fmt: skip
    master = simulate(
        apply_overrides(load_ssp(ssp, extract_dir=work / "unpacked"), [f"experiment.stop={STEPS * 1e-3}"])
    )
    return {host: host_jobs.result(f"{host}-armsim") for host in ("libcosim", "ecos")}, master


@pytest.mark.parametrize("host", ("libcosim", "ecos"))
def test_host_applies_the_exported_transformations(host_runs, host) -> None:
    runs, master = host_runs
    run = runs[host]
    ctrl_p = np.column_stack([run[f"controller.{n}"] for n in CTRL_OUT])  # Pa
    plant_p = np.column_stack([run[f"plant.{n}"] for n in PLANT_IN])  # bar
    # the controller's pressures reach the plant divided by 1e5 (one float64 product, as in our master);
    # ignored, the plant would get Pa as bar. Sampling as documented in test_cosim_hosts.py:
    if host == "libcosim":  # its observer samples before the transfer
        np.testing.assert_array_equal(plant_p[1:], ctrl_p[:-1] * 1e-5)
    else:  # Ecos shows the inputs the plant holds on the next step
        np.testing.assert_array_equal(plant_p, ctrl_p * 1e-5)
    # and the loop runs as in our master (Jacobi, the same exported system): the clockwise elbow in
    # degrees, converted and negated, is what the controller sees; trajectories equal to rounding
    # (1e-9 deg over 300 steps: libcosim and Ecos agree with our Jacobi master to 5e-14 rad in the
    # default study; a sign or unit error would be degrees)
    for name in PLANT_OUT:
        np.testing.assert_allclose(run[f"plant.{name}"], master[f"plant.{_contract(name)}"][: STEPS + 1],
                                   rtol=1e-9, atol=1e-9, err_msg=f"{host}: {name}")  # fmt: skip


def _contract(fmu_name: str) -> str:
    return {
        "shoulder_angle": "q1", "elbow_angle_cw": "q2", "shoulder_speed": "q1dot", "elbow_speed_cw": "q2dot",
        "shoulder_stiffness": "S1", "elbow_stiffness": "S2",
    }[fmu_name]  # fmt: skip
