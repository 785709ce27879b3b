"""Unit conversion and linear transformations on connections (:mod:`orchestrator.units`, the wiring check,
the master): each conversion against its exact factor and offset, inverses, composition with an explicit
transformation, refusals, and what a run records.

"Exact" means the float64 the FMI 2.0 definition gives with one rounding per coefficient:
``factor = f_src / f_dst`` and ``offset = (o_src - o_dst) / f_dst`` from the two BaseUnits.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.errors import SystemDescriptionError, WiringError
from softarm.orchestrator.master import simulate
from softarm.orchestrator.results import read_results, write_results
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import Connection, loads_system, system_from_dict, system_to_dict
from softarm.orchestrator.units import Transform, UnitConversionError, connection_transform
from softarm.orchestrator.wiring import resolve

DEG = 0.017453292519943295  # pi / 180 as float64 (the BaseUnit factor an FMU writes for deg)


def base(factor: float = 1.0, offset: float = 0.0, **exponents: int) -> tuple[float, ...]:
    """A ``Variable.base_unit`` tuple: (kg, m, s, A, K, mol, cd, rad, factor, offset)."""
    order = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    return (*(float(exponents.get(k, 0)) for k in order), factor, offset)


PA = base(kg=1, m=-1, s=-2)
BAR = base(1e5, kg=1, m=-1, s=-2)
KPA = base(1e3, kg=1, m=-1, s=-2)
RAD = base(rad=1)
DEG_U = base(DEG, rad=1)
RAD_S = base(s=-1, rad=1)
DEG_S = base(DEG, s=-1, rad=1)
NM_RAD = base(kg=1, m=2, s=-2, rad=-1)
NM_DEG = base(1 / DEG, kg=1, m=2, s=-2, rad=-1)  # 1 N.m/deg = 57.3 N.m/rad
KELVIN = base(K=1)
CELSIUS = base(1.0, 273.15, K=1)
FAHRENHEIT = base(5 / 9, 273.15 - 32 * 5 / 9, K=1)  # the temperature-like unit with factor and offset
METRE = base(m=1)

CASES = [
    ("bar", BAR, "Pa", PA, 1e5, 0.0),
    ("Pa", PA, "bar", BAR, 1 / 1e5, 0.0),
    ("kPa", KPA, "Pa", PA, 1e3, 0.0),
    ("Pa", PA, "kPa", KPA, 1 / 1e3, 0.0),
    ("deg", DEG_U, "rad", RAD, DEG, 0.0),
    ("rad", RAD, "deg", DEG_U, 1 / DEG, 0.0),
    ("deg/s", DEG_S, "rad/s", RAD_S, DEG, 0.0),
    ("rad/s", RAD_S, "deg/s", DEG_S, 1 / DEG, 0.0),
    ("N.m/deg", NM_DEG, "N.m/rad", NM_RAD, 1 / DEG, 0.0),
    ("N.m/rad", NM_RAD, "N.m/deg", NM_DEG, 1 / (1 / DEG), 0.0),
    ("degC", CELSIUS, "K", KELVIN, 1.0, 273.15),
    ("K", KELVIN, "degC", CELSIUS, 1.0, -273.15),
    ("degF", FAHRENHEIT, "degC", CELSIUS, (5 / 9) / 1.0, ((273.15 - 32 * 5 / 9) - 273.15) / 1.0),
]


@pytest.mark.parametrize(
    ("su", "sb", "du", "db", "factor", "offset"), CASES, ids=[f"{c[0]}->{c[2]}" for c in CASES]
)
def test_each_conversion_has_its_exact_factor_and_offset(su, sb, du, db, factor, offset) -> None:
    t, level, message = connection_transform(su, sb, du, db)
    assert (t.factor, t.offset) == (factor, offset)  # bit for bit: no tolerance
    assert level == "note" and f"converts '{su}' -> '{du}'" in message


def test_conversions_give_the_textbook_values() -> None:
    """Physical meaning, independent of how the coefficients are formed (tolerance: a few ulp)."""
    cases = [
        ((BAR, PA), 6.0, 6e5),
        ((PA, BAR), 6e5, 6.0),
        ((KPA, PA), 101.325, 101325.0),
        ((DEG_U, RAD), 180.0, math.pi),
        ((RAD, DEG_U), math.pi / 2, 90.0),
        ((NM_DEG, NM_RAD), 1.0, 180 / math.pi),
        ((CELSIUS, KELVIN), 0.0, 273.15),
        ((KELVIN, CELSIUS), 373.15, 100.0),
        ((FAHRENHEIT, CELSIUS), 212.0, 100.0),
        ((FAHRENHEIT, CELSIUS), 32.0, 0.0),
    ]
    for (sb, db), x, y in cases:
        t, _, _ = connection_transform("a", sb, "b", db)
        assert t(x) == pytest.approx(y, rel=4e-16, abs=1e-13), (sb, db, x)


@pytest.mark.parametrize(
    ("su", "sb", "du", "db", "factor", "offset"), CASES, ids=[f"{c[0]}->{c[2]}" for c in CASES]
)
def test_a_conversion_and_its_inverse_compose_to_identity(su, sb, du, db, factor, offset) -> None:
    forward, _, _ = connection_transform(su, sb, du, db)
    back, _, _ = connection_transform(du, db, su, sb)
    round_trip = forward.then(back)
    # each coefficient is rounded once per direction and once more when composed: the factor within
    # 4 ulp of 1, the offset within 4 ulp of the largest offset term involved
    eps = 2.2e-16
    assert round_trip.factor == pytest.approx(1.0, rel=4 * eps)
    scale = max(1.0, abs(forward.offset), abs(back.offset))
    assert round_trip.offset == pytest.approx(0.0, abs=4 * eps * scale)


def test_an_explicit_transformation_acts_in_the_source_unit_before_the_conversion() -> None:
    # a joint counted clockwise from another zero, in degrees: contract = -(x - 10 deg) in rad
    t, level, message = connection_transform("deg", DEG_U, "rad", RAD, Transform(-1.0, 10.0))
    assert (t.factor, t.offset) == (-1.0 * DEG, DEG * 10.0)
    # 30 deg clockwise from a zero at 10 deg: -20 deg; three roundings, within 2 ulp of 0.35 rad
    assert t(30.0) == pytest.approx(-20.0 * DEG, rel=0, abs=2 * 5.6e-17)
    assert "after the connection's own y = -1 * x + 10" in message
    # a temperature-like unit: both offsets add up (x degC -> 2 x + 1 degC -> K)
    t, _, _ = connection_transform("degC", CELSIUS, "K", KELVIN, Transform(2.0, 1.0))
    assert (t.factor, t.offset) == (2.0, 1.0 + 273.15)
    # with equal units only the explicit part acts
    t, level, _ = connection_transform("rad", RAD, "rad", RAD, Transform(-1.0, 0.5))
    assert (t.factor, t.offset, level) == (-1.0, 0.5, "note")


def test_transform_algebra() -> None:
    a, b = Transform(2.0, 3.0), Transform(-0.5, 1.0)
    assert a.then(b)(7.0) == b(a(7.0))
    assert a.inverse()(a(7.0)) == 7.0
    assert Transform().identity and not a.identity
    assert str(Transform(-1.0, -2.5)) == "y = -1 * x - 2.5"
    for bad in (math.inf, -math.inf, math.nan, 0.0):
        with pytest.raises(UnitConversionError, match="factor must be a finite non-zero number"):
            Transform(bad)
    with pytest.raises(UnitConversionError, match="offset must be a finite number"):
        Transform(1.0, math.nan)


def test_different_base_units_are_an_error_naming_both_units() -> None:
    t, level, message = connection_transform("deg", DEG_U, "m", METRE)
    assert t is None and level == "error"
    assert message == ("unit mismatch ('deg' [rad1] -> 'm' [m1]): different base units cannot be converted")
    t, level, message = connection_transform("bar", None, "Pa", PA)
    assert t is None and "give no BaseUnit of 'bar'" in message


def test_a_missing_unit_passes_the_value_unchanged_with_a_warning() -> None:
    t, level, message = connection_transform(None, None, "Pa", PA)
    assert t.identity and level == "warning" and "the source declares no unit" in message
    t, level, message = connection_transform("rad", RAD, "", None, Transform(-1.0))
    assert (t.factor, t.offset, level) == (-1.0, 0.0, "warning")
    assert "the target declares no unit" in message


# ------------------------------------------------------------------------- through the master


def source_and_sink(
    src_unit: str | None, src_base, dst_unit: str | None, dst_base, value: float = 2.0, types=None
) -> dict[str, FunctionSlave]:
    """``a.y`` (constant ``value``) -> ``b.u``; ``b.z`` echoes its input."""
    a = FunctionSlave("a", {"y": value}, lambda t, h, u: {}, units={"y": src_unit}, types=types)
    b = FunctionSlave(
        "b", {"z": 0.0}, lambda t, h, u: {"z": u["u"]}, inputs={"u": 0.0}, units={"u": dst_unit}, types=types
    )
    a.variables["y"] = replace(a.variables["y"], base_unit=src_base)
    b.variables["u"] = replace(b.variables["u"], base_unit=dst_base)
    return {"a": a, "b": b}


def one_connection(connection: str | dict) -> object:
    return system_from_dict(
        {
            "experiment": {"stop": 0.3, "step": 0.1, "algorithm": "gauss-seidel", "order": ["a", "b"]},
            "components": {"a": {}, "b": {}},
            "connections": [connection],
        }
    )


def test_the_master_applies_conversion_and_transformation_where_inputs_are_set(tmp_path: Path) -> None:
    system = one_connection({"from": "a.y", "to": "b.u", "factor": -1.0, "offset": 0.5})
    res = simulate(system, source_and_sink("bar", BAR, "Pa", PA, value=2.0))
    expected = (-2.0 + 0.5) * 1e5  # explicit part in bar, then bar -> Pa: exact in float64
    np.testing.assert_array_equal(res["b.u"], expected)
    np.testing.assert_array_equal(res["b.z"][1:], expected)  # what the FMU received
    np.testing.assert_array_equal(res["a.y"], 2.0)  # the source in its own unit
    assert res.unit("a.y") == "bar" and res.unit("b.u") == "Pa"
    assert res.conversions == (
        {"input": "b.u", "unit": "Pa", "from": "a.y", "from_unit": "bar", "factor": -1e5, "offset": 0.5e5},
    )
    write_results(res, tmp_path)
    units = json.loads((tmp_path / "units.json").read_text())
    assert units["a.y"] == "bar" and units["b.u"] == "Pa"
    assert units["conversions"] == {
        "b.u": {"unit": "Pa", "from": "a.y", "from_unit": "bar", "factor": -1e5, "offset": 0.5e5}
    }
    back = read_results(tmp_path)
    assert back.conversions == res.conversions and back.units == res.units


def test_a_plain_connection_copies_bit_for_bit_and_records_no_conversion() -> None:
    value = 0.1 + 0.2  # not representable as a short decimal: a copy keeps every bit
    res = simulate(one_connection("a.y -> b.u"), source_and_sink("Pa", PA, "Pa", PA, value=value))
    np.testing.assert_array_equal(res["b.u"], value)
    assert res.conversions == ()


def test_a_missing_unit_is_a_run_warning_and_the_value_passes_unchanged() -> None:
    res = simulate(one_connection("a.y -> b.u"), source_and_sink(None, None, "Pa", PA, value=3.0))
    np.testing.assert_array_equal(res["b.u"], 3.0)
    assert res.messages[0].startswith("[WARNING] wiring: connection a.y -> b.u: 'a.y' declares no unit")


def test_wiring_notes_name_the_conversion() -> None:
    wiring = resolve(one_connection("a.y -> b.u"), source_and_sink("deg", DEG_U, "rad", RAD))
    assert wiring.notes == ("connection a.y -> b.u: converts 'deg' -> 'rad': y = 0.0174532925199 * x",)
    assert wiring.transform(0).factor == DEG


def test_refusals_list_every_problem() -> None:
    with pytest.raises(WiringError) as err:
        resolve(one_connection("a.y -> b.u"), source_and_sink("deg", DEG_U, "m", METRE))
    assert "unit mismatch ('deg' [rad1] -> 'm' [m1])" in str(err.value)
    types = {"y": "Integer", "u": "Integer"}
    with pytest.raises(WiringError, match=r"transformation .* needs a Real connection, this one is Integer"):
        resolve(
            one_connection({"from": "a.y", "to": "b.u", "factor": 2.0}),
            source_and_sink(None, None, None, None, value=1, types=types),
        )
    built = replace(one_connection("a.y -> b.u"), connections=(Connection("a", "y", "b", "u", math.inf),))
    with pytest.raises(WiringError, match="factor must be a finite non-zero number, got inf"):
        resolve(built, source_and_sink("Pa", PA, "Pa", PA))


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ("factor = inf", r"connections\[0\].factor must be finite, got inf"),
        ("factor = nan", r"connections\[0\].factor must be finite, got nan"),
        ("offset = -inf", r"connections\[0\].offset must be finite, got -inf"),
        ("factor = 0.0", r"connections\[0\].factor must be non-zero"),
        ('factor = "2"', r"connections\[0\].factor must be a number, got '2'"),
        ("gain = 2.0", r"unknown key connections\[0\].gain"),
        ("suppress_unit_conversion = 1", r"suppress_unit_conversion must be true or false, got 1"),
    ],
)
def test_toml_refuses_bad_transformations(entry: str, message: str) -> None:
    text = f"""
[experiment]
stop = 1.0
step = 0.1
[components.a]
[components.b]
[[connections]]
from = "a.y"
to = "b.u"
{entry}
"""
    with pytest.raises(SystemDescriptionError, match=message):
        loads_system(text)


def test_toml_forms_round_trip() -> None:
    text = """
connections = [
    "a.y -> b.u",
    { from = "a.y", to = "b.v", factor = -1.0, offset = 0.25 },
    { from = "a.y", to = "b.w", suppress_unit_conversion = true },
]
[experiment]
stop = 1.0
step = 0.1
[components.a]
[components.b]
"""
    system = loads_system(text)
    assert system.connections == (
        Connection("a", "y", "b", "u"),
        Connection("a", "y", "b", "v", -1.0, 0.25),
        Connection("a", "y", "b", "w", 1.0, 0.0, True),
    )
    data = system_to_dict(system)
    assert data["connections"][0] == "a.y -> b.u"  # the plain form stays a string
    assert system_from_dict(data) == system
