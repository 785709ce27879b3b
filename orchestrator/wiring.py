"""Check a system against its slaves' interfaces and resolve it into what the master runs.

:func:`resolve` collects every problem (unknown names with suggestions, causality, type and unit
mismatches, inputs driven twice, unconnected inputs without a start value, bad parameter overrides,
unknown recorded variables) and raises one :class:`WiringError` listing them all.

Units. A Real connection between two units with the same base-unit exponents converts the value by
the FMUs' ``BaseUnit`` factor and offset (``bar -> Pa``, ``deg -> rad``), composed with the connection's
own ``factor``/``offset`` (applied first, in the source's unit); see :mod:`orchestrator.units`. Each
such connection gets a note in :attr:`Wiring.notes`. A connection with a unit on one end only passes the
value unchanged, with a warning in :attr:`Wiring.warnings` naming the variable without a unit.
Different base units, undefined units that differ, and a transformation on a non-Real connection are
problems.

The Gauss-Seidel order, when not given, is derived by :func:`derive_order`: a connection ``a.y -> b.u``
requires ``a`` before ``b`` unless ``a.y`` declares that it does not depend directly on ``a``'s inputs
(its value at t_k is then known before ``a`` steps). Instances without any direct feedthrough go last.
An output without declared dependencies is assumed to depend on all inputs (FMI 2.0 rule).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

from .errors import WiringError, did_you_mean
from .slaves import Slave, Variable
from .system import Component, System, Value
from .units import Transform, UnitConversionError, connection_transform

__all__ = ["Port", "Wiring", "derive_order", "feeds_through", "has_feedthrough", "resolve"]

_EXCHANGEABLE = ("Real", "Integer", "Boolean", "Enumeration")


@dataclass(frozen=True)
class Port:
    """A variable of an instance: contract name, the FMU's name for it, and its metadata."""

    instance: str
    name: str
    fmu_name: str
    variable: Variable

    @property
    def ref(self) -> str:
        """``instance.name`` (contract name): the recorded column name."""
        return f"{self.instance}.{self.name}"


@dataclass(frozen=True)
class Wiring:
    """A checked system, in FMU names.

    Attributes
    ----------
    order
        Execution order of the instances (the Gauss-Seidel order; Jacobi steps them in this order too).
    connections
        ``(source, target)`` ports.
    parameters
        Per instance: FMU variable name -> value.
    record
        The recorded ports, wildcards expanded, duplicates removed.
    transforms
        Per connection (same order), the map from the source value to the target value: the explicit
        transformation composed with the unit conversion; identity for a plain copy. Empty means all
        identity.
    notes, warnings
        One line per converted or transformed connection, and per connection with a unit on one end only.
    """

    order: tuple[str, ...]
    connections: tuple[tuple[Port, Port], ...]
    parameters: Mapping[str, Mapping[str, Value]]
    record: tuple[Port, ...]
    transforms: tuple[Transform, ...] = ()
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    def transform(self, index: int) -> Transform:
        """The map of connection ``index`` (identity when :attr:`transforms` is empty)."""
        return self.transforms[index] if self.transforms else Transform()


def resolve(system: System, slaves: Mapping[str, Slave]) -> Wiring:
    """Check ``system`` against ``slaves`` (one per component, by instance name) and resolve it.

    Raises
    ------
    WiringError
        Listing every problem found.
    """
    problems: list[str] = []
    comps = {c.name: c for c in system.components}
    for name in comps:
        if name not in slaves:
            problems.append(f"no slave for instance '{name}'")
    for name in slaves:
        if name not in comps:
            problems.append(f"slave '{name}' is not a component of the system{did_you_mean(name, comps)}")
    if problems:
        raise WiringError(problems)

    for c in system.components:
        for cname, fname in c.rename.items():
            if fname not in slaves[c.name].variables:
                problems.append(
                    f"components.{c.name}.rename.{cname}: the FMU has no variable "
                    f"'{fname}'{did_you_mean(fname, slaves[c.name].variables)}"
                )

    def port(inst: str, name: str, what: str, causality: str | None = None) -> Port | None:
        if inst not in comps:
            problems.append(f"{what}: unknown instance '{inst}'{did_you_mean(inst, comps)}")
            return None
        comp, slave = comps[inst], slaves[inst]
        fname = comp.fmu_name(name)
        if fname not in slave.variables:
            # suggest names of the causality this end needs (an output for a source, an input for a target)
            fitting = [
                _contract(comp, n)
                for n, v in slave.variables.items()
                if causality is None or v.causality == causality
            ]
            listing = "its variables" if causality is None else f"its {causality}s"
            problems.append(
                f"{what}: instance '{inst}' has no variable '{name}'{did_you_mean(name, fitting, listing)}"
            )
            return None
        return Port(inst, name, fname, slave.variables[fname])

    connections: list[tuple[Port, Port]] = []
    transforms: list[Transform] = []
    notes: list[str] = []
    warnings: list[str] = []
    driven: dict[tuple[str, str], list[str]] = {}
    for conn in system.connections:
        what = f"connection {conn}"
        src = port(conn.source, conn.source_var, what, "output")
        dst = port(conn.target, conn.target_var, what, "input")
        if src is None or dst is None:
            continue
        ok = True
        if src.variable.causality != "output":
            problems.append(f"{what}: '{src.ref}' is not an output (causality {src.variable.causality})")
            ok = False
        if dst.variable.causality != "input":
            problems.append(f"{what}: '{dst.ref}' is not an input (causality {dst.variable.causality})")
            ok = False
        types = dict.fromkeys((src.variable.type, dst.variable.type))
        unusable = [t for t in types if t not in _EXCHANGEABLE]
        if unusable:  # named first: an FMI 3.0 Float32 is no Real with another spelling
            problems.append(f"{what}: {' and '.join(unusable)} variables cannot be exchanged by this master")
            ok = False
        elif src.variable.type != dst.variable.type:
            problems.append(f"{what}: type mismatch ({src.variable.type} -> {dst.variable.type})")
            ok = False
        transform = Transform()
        if ok and src.variable.type != "Real":
            if conn.transformed:
                problems.append(
                    f"{what}: a transformation (factor {conn.factor:g}, offset {conn.offset:g}) needs a Real "
                    f"connection, this one is {src.variable.type}"
                )
                ok = False
        elif ok:
            sv, dv = src.variable, dst.variable
            try:
                explicit = Transform(conn.factor, conn.offset)
            except UnitConversionError as exc:  # a Connection built in code, not form-checked
                found, level, message = None, "error", f"transformation: {exc}"
            else:
                if conn.suppress_unit_conversion:
                    found, level = explicit, "note" if (sv.unit != dv.unit or not explicit.identity) else ""
                    message = f"no unit conversion (suppressed), '{sv.unit}' -> '{dv.unit}': {explicit}"
                else:
                    found, level, message = connection_transform(
                        sv.unit, sv.base_unit, dv.unit, dv.base_unit, explicit
                    )
            if found is None:
                problems.append(f"{what}: {message}")
                ok = False
            else:
                transform = found
                if level == "warning":
                    unitless = src.ref if not sv.unit else dst.ref
                    warnings.append(f"{what}: '{unitless}' declares no unit; {message}")
                elif level == "note":
                    notes.append(f"{what}: {message}")
        driven.setdefault((dst.instance, dst.fmu_name), []).append(str(conn))
        if ok:
            connections.append((src, dst))
            transforms.append(transform)
    for (inst, fname), conns in driven.items():
        if len(conns) > 1:
            problems.append(f"input '{inst}.{fname}' is driven {len(conns)} times: {'; '.join(conns)}")

    for c in system.components:
        for var in slaves[c.name].variables.values():
            if var.causality == "input" and var.start is None and (c.name, var.name) not in driven:
                problems.append(
                    f"input '{c.name}.{_contract(c, var.name)}' is not connected and has no start value"
                )

    parameters = {c.name: _parameters(c, slaves[c.name], problems) for c in system.components}
    record = _record(system, comps, slaves, port, problems)
    if problems:
        raise WiringError(problems)
    order = system.experiment.order or derive_order(system.names, connections, slaves)
    kept = tuple(transforms) if any(not t.identity for t in transforms) else ()
    return Wiring(tuple(order), tuple(connections), parameters, record, kept, tuple(notes), tuple(warnings))


def derive_order(
    names: Sequence[str], connections: Iterable[tuple[Port, Port]], slaves: Mapping[str, Slave]
) -> tuple[str, ...]:
    """Gauss-Seidel order from direct-feedthrough dependencies (see the module docstring).

    Instances with direct feedthrough on some output come first, sorted so that each comes after the
    instances whose feedthrough outputs it consumes (ties and cycles broken by the listed order). Then
    come the instances none of whose outputs depends directly on its inputs (e.g. a plant), in listed
    order: their outputs at t_k are known before they step.
    """
    connections = list(connections)
    before: dict[str, set[str]] = {n: set() for n in names}
    for src, dst in connections:
        if src.instance != dst.instance and feeds_through(src, slaves[src.instance]):
            before[dst.instance].add(src.instance)
    last = [n for n in names if not has_feedthrough(slaves[n])]
    order: list[str] = []
    remaining = [n for n in names if n not in last]
    while remaining:
        free = [n for n in remaining if not (before[n] & set(remaining))]
        pick = free[0] if free else remaining[0]  # a cycle: break it at the first listed instance
        order.append(pick)
        remaining.remove(pick)
    return (*order, *last)


def has_feedthrough(slave: Slave) -> bool:
    """Whether some output of ``slave`` depends directly on its inputs (undeclared counts as yes)."""
    outputs = [v for v in slave.variables.values() if v.causality == "output"]
    return any(feeds_through(Port("", v.name, v.name, v), slave) for v in outputs)


def feeds_through(src: Port, slave: Slave) -> bool:
    """Whether the output ``src`` of ``slave`` depends directly on one of its inputs (undeclared
    dependencies count as yes)."""
    deps = src.variable.depends_on
    if deps is None:  # undeclared: depends on every input (there may be none)
        return any(v.causality == "input" for v in slave.variables.values())
    return any(slave.variables[d].causality == "input" for d in deps if d in slave.variables)


def _parameters(comp: Component, slave: Slave, problems: list[str]) -> dict[str, Value]:
    out: dict[str, Value] = {}
    params = [_contract(comp, v.name) for v in slave.variables.values() if v.causality == "parameter"]
    for name, value in comp.parameters.items():
        what = f"{comp.name}.{name}"  # as --set names it (and `softarm params` lists it)
        var = slave.variables.get(comp.fmu_name(name))
        if var is None:
            problems.append(
                f"{what}: instance '{comp.name}' has no variable '{name}'{did_you_mean(name, params)}"
            )
        elif var.causality != "parameter":
            problems.append(
                f"{what}: '{name}' is not a parameter (causality {var.causality}); "
                "only causality=parameter variables can be set"
            )
        elif var.variability not in ("fixed", "tunable"):
            problems.append(f"{what}: '{name}' has variability {var.variability}, not fixed or tunable")
        elif not _fits(value, var.type):
            takes = _TAKES.get(var.type, "another kind of value")
            article = "an" if var.type[:1] in "AEIOU" else "a"
            problems.append(f"{what} = {value!r}: {article} {var.type} parameter takes {takes}")
        else:
            out[var.name] = float(value) if var.type == "Real" else value
    return out


#: what a parameter of each type takes, for a message
_TAKES = {
    "Real": "a number",
    "Integer": "a whole number",
    "Enumeration": "a whole number",
    "Boolean": "true or false",
    "String": "a string",
}


def _fits(value: Value, vtype: str) -> bool:
    if isinstance(value, bool):
        return vtype == "Boolean"
    if isinstance(value, int):
        return vtype in ("Real", "Integer", "Enumeration")
    if isinstance(value, float):
        return vtype == "Real"
    return vtype == "String"


def _record(
    system: System,
    comps: Mapping[str, Component],
    slaves: Mapping[str, Slave],
    port: Callable[[str, str, str], Port | None],
    problems: list[str],
) -> tuple[Port, ...]:
    ports: dict[str, Port] = {}
    for ref in system.record:
        inst, _, name = ref.partition(".")
        if ref == "*" or (name == "*" and inst in comps):
            for c in system.components if ref == "*" else [comps[inst]]:
                for var in slaves[c.name].variables.values():
                    if var.causality in ("input", "output") and var.type in _EXCHANGEABLE:
                        p = Port(c.name, _contract(c, var.name), var.name, var)
                        ports.setdefault(p.ref, p)
            continue
        if not name:
            problems.append(f"record: '{ref}' must be 'instance.variable', 'instance.*' or '*'")
            continue
        p = port(inst, name, f"record '{ref}'")
        if p is None:
            continue
        if p.variable.type not in _EXCHANGEABLE:
            problems.append(f"record '{ref}': {p.variable.type} variables cannot be recorded")
            continue
        ports.setdefault(p.ref, p)
    return tuple(ports.values())


def _contract(comp: Component, fmu_name: str) -> str:
    for cname, fname in comp.rename.items():
        if fname == fmu_name:
            return cname
    return fmu_name


def _contract_names(comp: Component, slave: Slave) -> list[str]:
    return [_contract(comp, n) for n in slave.variables]
