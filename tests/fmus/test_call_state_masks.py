"""The one call-state table in C: ``fmi2_call_states.h`` is generated from ``slave_base.CALL_STATES``, and
both C FMI layers (``fmus/c/python_host/``, ``fmus/c/models/``) check their calls against its masks."""

from __future__ import annotations

import re

from softarm.fmus.c_sources import (
    COMMON_SOURCE,
    MODELS_DIR,
    PYTHON_HOST_SOURCE,
    call_states_header,
    models_sources,
    python_host_sources,
    state_constant,
)
from softarm.fmus.slave_base import CALL_STATES, STATES

SETTERS = {f"fmi2Set{t}" for t in ("Real", "Integer", "Boolean", "String")}


def checks(source: str, call: str) -> bool:
    """Whether a C layer checks ``call`` against its mask (one call, or a table of masks per type)."""
    return f"CHECK_STATE({call})" in source or f"MASK_{call}," in source or f"MASK_{call}}}" in source


def masks(header: str) -> dict[str, frozenset[str]]:
    """``call -> states`` read back from the generated header's ``#define MASK_...`` lines."""
    constants = dict(re.findall(r"\b(ST_\w+) = (\d+)", header))
    names = {int(constants[state_constant(s)]): s for s in STATES}
    out = {}
    for call, bits in re.findall(r"#define MASK_(\w+) \((.*)\)$", header, flags=re.MULTILINE):
        out[call] = frozenset(names[int(constants[c])] for c in re.findall(r"1u << (ST_\w+)", bits))
    return out


def test_the_header_holds_exactly_the_table() -> None:
    header = call_states_header()
    assert masks(header) == CALL_STATES
    # the state names the C messages use, in the order of the ST_ constants
    listed = re.search(r"#define FMI2_STATE_NAME_LIST (.*)$", header, flags=re.MULTILINE).group(1)
    assert tuple(re.findall(r'"([^"]*)"', listed)) == STATES
    assert all(f"{state_constant(s)} = {k}" in header for k, s in enumerate(STATES))


def test_the_native_layer_checks_every_call_of_the_table() -> None:
    source = (MODELS_DIR / "fmi2_functions.c").read_text(encoding="utf-8")
    assert [call for call in CALL_STATES if not checks(source, call)] == []
    assert "is not allowed in state" not in source  # the refusal is the common one


def test_the_python_host_checks_every_call_but_the_setters() -> None:
    """A setter's variables are checked first (the message says when each can be set): the slave does it."""
    source = PYTHON_HOST_SOURCE.read_text(encoding="utf-8")
    unchecked = [call for call in CALL_STATES if not checks(source, call)]
    assert unchecked == [call for call in CALL_STATES if call in SETTERS]
    assert "is not allowed in state" not in source


def test_both_layers_compile_in_the_common_file() -> None:
    assert COMMON_SOURCE in python_host_sources() and COMMON_SOURCE in models_sources()
    assert PYTHON_HOST_SOURCE in python_host_sources() and PYTHON_HOST_SOURCE not in models_sources()
    assert all(p.is_file() for p in (*python_host_sources(), *models_sources()))
