"""System description as data: experiment, components (FMUs), connections and recorded variables.

A system is read from TOML (:func:`load_system`, :func:`loads_system`) or built from a plain dict of
the same shape (:func:`system_from_dict`), so that a built-in default system can be written in code::

    [experiment]
    start = 0.0
    stop = 40.0
    step = 1e-3
    algorithm = "gauss-seidel"        # or "jacobi"
    order = ["controller", "plant"]   # optional (Gauss-Seidel only)
    record_every = 1                  # record every n-th communication point (t0 and t_N always)
    final_row = "step"                # Gauss-Seidel: how the last row is completed ("step" | "hold")

    [components.plant]
    fmu = "{fmus}/SoftArmPlant.fmu"   # placeholder, relative (to the TOML's folder) or absolute path
    [components.plant.parameters]
    m1 = 1.2
    [components.plant.rename]         # contract name -> this FMU's variable name
    q1 = "joint1.angle"
    # optional: how the FMU runs; default co-simulation if it offers it, else model exchange
    # interface = "model-exchange"
    # [components.plant.solver]      # model exchange only: how the master integrates it
    # method = "rk4"                  # or "cvode", "rk45", "bdf"
    # max_step = 1e-3                 # rk4: the longest sub-step [s] (default: the communication step)
    # rtol = 1e-8                     # variable-step methods: tolerances (atol default: rtol * nominal)

    [[connections]]
    from = "plant.q1"
    to = "controller.q1"
    factor = -1.0                     # optional: y = factor * x + offset, in the source's unit
    offset = 0.0                      # (before any unit conversion; see orchestrator.units)
    suppress_unit_conversion = false  # optional: true = no unit conversion on this connection
    # or: connections = ["plant.q1 -> controller.q1", ...]  (a list may mix both forms)

    [record]
    variables = ["plant.q1", "controller.*"]   # default "*": every input and output

Everything here is checked for form only; whether names exist in the FMUs is checked by
:func:`orchestrator.wiring.resolve`. All checks raise :class:`SystemDescriptionError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import SystemDescriptionError, did_you_mean

__all__ = [
    "ALGORITHMS",
    "FINAL_ROWS",
    "INTERFACES",
    "SOLVER_METHODS",
    "Component",
    "Connection",
    "Experiment",
    "Solver",
    "System",
    "Value",
    "apply_overrides",
    "load_system",
    "loads_system",
    "override_data",
    "parse_value",
    "replace_fmu",
    "system_from_dict",
    "system_to_dict",
]

Value = bool | int | float | str
ALGORITHMS = ("gauss-seidel", "jacobi")
FINAL_ROWS = ("step", "hold")
#: how a component's FMU is run: the FMU steps itself, or the master integrates its states
INTERFACES = ("co-simulation", "model-exchange")
#: the methods the master integrates a model-exchange component with (see :class:`Solver`)
SOLVER_METHODS = ("rk4", "cvode", "rk45", "bdf")
#: the methods among them with a fixed step (no tolerances)
FIXED_STEP_METHODS = ("rk4",)
#: the relative tolerance of the variable-step methods when the description gives none
DEFAULT_RTOL = 1e-8
_STEP_RTOL = 1e-9  # (stop - start) / step may differ from an integer by this much (relative)
_PLACEHOLDER = re.compile(r"\{(\w+)\}")


@dataclass(frozen=True)
class Experiment:
    """Fixed-step experiment on the grid ``t_k = start + k * step``, ``k = 0 ... n_steps``.

    Attributes
    ----------
    stop, step, start
        Stop time, communication step and start time [s].
    algorithm
        ``"gauss-seidel"`` or ``"jacobi"``.
    order
        Gauss-Seidel order of the instances, or None to derive it (see :mod:`orchestrator.master`).
    record_every
        Record every n-th communication point; t0 and the final time are always recorded.
    final_row
        Gauss-Seidel only: ``"step"`` steps the instances recorded after their doStep once more at t_N
        (over [t_N, t_N + step)) to fill the last row; ``"hold"`` repeats their last computed outputs.
    """

    stop: float
    step: float
    start: float = 0.0
    algorithm: str = "gauss-seidel"
    order: tuple[str, ...] | None = None
    record_every: int = 1
    final_row: str = "step"

    @property
    def n_steps(self) -> int:
        """Number of communication steps N = (stop - start) / step (checked to be an integer)."""
        return round((self.stop - self.start) / self.step)

    def time(self, k: int) -> float:
        """Communication point ``t_k = start + k * step`` from the integer k (no accumulated drift)."""
        return self.start + k * self.step


@dataclass(frozen=True)
class Solver:
    """How the master integrates a model-exchange component over each communication step.

    Attributes
    ----------
    method
        ``"rk4"``: classical Runge-Kutta with equal fixed sub-steps; ``"cvode"``: SUNDIALS CVODE (BDF,
        Newton with a dense Jacobian, root finding on the event indicators) as fmpy ships it;
        ``"rk45"``, ``"bdf"``: ``scipy.integrate.solve_ivp``'s RK45 and BDF.
    max_step
        ``"rk4"``: the longest sub-step [s]; a communication step of length h takes
        ``n = ceil(h / max_step * (1 - 1e-9))`` equal sub-steps (at least one), the rule of a
        co-simulation FMU with the same ``h_max``. None: one sub-step per communication step. Variable-step
        methods: the longest internal step [s]; None: no limit.
    rtol, atol
        Variable-step methods only: the relative and absolute tolerance of the local error; None:
        ``rtol`` :data:`DEFAULT_RTOL`, ``atol`` ``rtol`` times each state's nominal value. None for
        ``"rk4"``.
    """

    method: str = "cvode"
    max_step: float | None = None
    rtol: float | None = None
    atol: float | None = None

    @property
    def fixed_step(self) -> bool:
        """Whether the method has a fixed step (``"rk4"``)."""
        return self.method in FIXED_STEP_METHODS

    @property
    def relative_tolerance(self) -> float:
        """``rtol``, or :data:`DEFAULT_RTOL` when none is given."""
        return DEFAULT_RTOL if self.rtol is None else self.rtol

    def to_data(self) -> dict[str, Any]:
        """The TOML form (the keys that are set)."""
        fields = dataclasses.fields(self)
        return {f.name: getattr(self, f.name) for f in fields if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class Component:
    """One FMU instance.

    Attributes
    ----------
    name
        Instance name (used in ``instance.variable`` references).
    fmu
        Path of the FMU, or None when the caller supplies the slave object itself.
    parameters
        Parameter values by contract name (applied before initialisation). Do not mutate.
    rename
        Contract name -> this FMU's variable name, for FMUs whose names differ from the contract.
    interface
        ``"co-simulation"`` or ``"model-exchange"``; None: co-simulation when the FMU offers it, else
        model exchange.
    solver
        How the master integrates the component when it runs as model exchange; None: the default
        :class:`Solver` (CVODE).
    """

    name: str
    fmu: Path | None = None
    parameters: dict[str, Value] = field(default_factory=dict)
    rename: dict[str, str] = field(default_factory=dict)
    interface: str | None = None
    solver: Solver | None = None

    def fmu_name(self, name: str) -> str:
        """The FMU's name for contract variable ``name``."""
        return self.rename.get(name, name)


@dataclass(frozen=True)
class Connection:
    """``source.source_var -> target.target_var`` (contract names), optionally transformed.

    Attributes
    ----------
    factor, offset
        Explicit linear transformation ``y = factor * x + offset`` applied to the source value in the
        source's unit, before the unit conversion the wiring check derives (:mod:`orchestrator.units`).
        Real connections only; the default (1, 0) passes the value unchanged.
    suppress_unit_conversion
        Do not convert units on this connection (SSP's ``suppressUnitConversion``): the explicit
        transformation is then the whole map, e.g. one that already includes the conversion.
    """

    source: str
    source_var: str
    target: str
    target_var: str
    factor: float = 1.0
    offset: float = 0.0
    suppress_unit_conversion: bool = False

    @property
    def transformed(self) -> bool:
        """Whether the connection has an explicit transformation."""
        return self.factor != 1.0 or self.offset != 0.0

    def __str__(self) -> str:
        return f"{self.source}.{self.source_var} -> {self.target}.{self.target_var}"

    def to_data(self) -> str | dict[str, Any]:
        """The TOML form: the string for a plain connection, else a table with factor and offset."""
        if not self.transformed and not self.suppress_unit_conversion:
            return str(self)
        table: dict[str, Any] = {
            "from": f"{self.source}.{self.source_var}",
            "to": f"{self.target}.{self.target_var}",
            "factor": self.factor,
            "offset": self.offset,
        }
        if self.suppress_unit_conversion:
            table["suppress_unit_conversion"] = True
        return table


@dataclass(frozen=True)
class System:
    """A complete co-simulation set-up (form-checked; see :func:`orchestrator.wiring.resolve`)."""

    experiment: Experiment
    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    record: tuple[str, ...] = ("*",)

    @property
    def names(self) -> tuple[str, ...]:
        """Instance names in the listed order."""
        return tuple(c.name for c in self.components)

    def component(self, name: str) -> Component:
        """The component called ``name``."""
        for c in self.components:
            if c.name == name:
                return c
        raise SystemDescriptionError(f"no component '{name}'{did_you_mean(name, self.names)}")


# --------------------------------------------------------------------------------------- reading


def load_system(path: str | Path, placeholders: Mapping[str, str | Path] | None = None) -> System:
    """Read a system from a TOML file; relative FMU paths are resolved against its folder.

    Parameters
    ----------
    path
        The TOML file.
    placeholders
        Values for ``{name}`` placeholders in FMU paths, e.g. ``{"fmus": "/abs/fmus"}``.
    """
    path = Path(path)
    text = read_system_text(path)
    base_dir = Path(os.path.abspath(path)).parent  # not resolve(): a symlink loop raises RuntimeError there
    return loads_system(text, base_dir=base_dir, placeholders=placeholders, source=str(path))


def read_system_text(path: Path) -> str:
    """The text of a system file; an unreadable or non-UTF-8 file raises a one-line error naming it."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SystemDescriptionError(f"cannot read system file {path}: {exc.strerror or exc}") from exc
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SystemDescriptionError(
            f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            "TOML files are UTF-8"
        ) from exc


def loads_system(
    text: str,
    base_dir: str | Path | None = None,
    placeholders: Mapping[str, str | Path] | None = None,
    source: str = "<string>",
) -> System:
    """Read a system from TOML text (see :func:`load_system`); ``source`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SystemDescriptionError(f"{source}: invalid TOML: {_one_line(str(exc))}") from exc
    return system_from_dict(data, base_dir=base_dir, placeholders=placeholders)


def system_from_dict(
    data: Mapping[str, Any],
    base_dir: str | Path | None = None,
    placeholders: Mapping[str, str | Path] | None = None,
) -> System:
    """Build and form-check a :class:`System` from a dict shaped like the TOML file.

    Parameters
    ----------
    data
        ``{"experiment": {...}, "components": {name: {"fmu": ..., "parameters": {...}}},
        "connections": [...], "record": {"variables": [...]}}``.
    base_dir
        Folder that relative FMU paths are resolved against; None leaves them as given.
    placeholders
        Values for ``{name}`` placeholders in FMU paths.
    """
    # every section is checked even when an earlier one fails: all problems are reported at once
    problems: list[str] = []

    def checked(fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except SystemDescriptionError as exc:
            problems.extend(exc.problems)
            return None

    if not isinstance(data, Mapping):
        raise SystemDescriptionError(f"a system description must be a table, got {type(data).__name__}")
    checked(_check_keys, data, {"experiment", "components", "connections", "record"}, "")
    experiment = checked(lambda: _experiment(_table(data, "experiment", required=True)))
    comp_table = checked(lambda: _table(data, "components", required=True)) or {}
    if "components" in data and isinstance(data["components"], Mapping) and not comp_table:
        problems.append("components must define at least one component")
    found: list[Component] = []
    for name in comp_table:
        comp = checked(
            lambda n=name: _component(
                n, _table(comp_table, n, prefix="components."), base_dir, placeholders or {}
            )
        )
        if comp is not None:
            found.append(comp)
    components = tuple(found)
    names = tuple(c.name for c in components)
    connections = checked(lambda: tuple(_connections(data.get("connections", []))))
    record = checked(_record, data)
    if experiment is not None and experiment.order is not None and len(components) == len(comp_table):
        checked(_check_order, experiment.order, names)
    if problems:
        raise SystemDescriptionError.of(problems)
    return System(experiment, components, connections, record)


def _record(data: Mapping[str, Any]) -> tuple[str, ...]:
    record_table = _table(data, "record")
    _check_keys(record_table, {"variables"}, "record.")
    raw_record = record_table.get("variables", "*")
    record = (raw_record,) if isinstance(raw_record, str) else raw_record
    if not isinstance(record, list | tuple) or not all(isinstance(r, str) for r in record):
        raise SystemDescriptionError(
            f"record.variables must be a string or a list of strings, got {raw_record!r}"
        )
    return tuple(record)


def _experiment(table: Mapping[str, Any]) -> Experiment:
    problems: list[str] = []
    try:
        _check_keys(table, {f.name for f in dataclasses.fields(Experiment)}, "experiment.")
    except SystemDescriptionError as exc:
        problems.extend(exc.problems)
    values: dict[str, float] = {}
    for key, default in (("start", 0.0), ("stop", None), ("step", None)):
        if key not in table and default is None:
            problems.append(f"experiment.{key} is required")
            continue
        try:
            values[key] = _real(table.get(key, default), f"experiment.{key}")
        except SystemDescriptionError as exc:
            problems.extend(exc.problems)
    start, stop, step = values.get("start"), values.get("stop"), values.get("step")
    if step is not None and step <= 0:
        problems.append(f"experiment.step must be > 0, got {step:g}")
    if start is not None and stop is not None and stop <= start:
        problems.append(f"experiment.stop must be > experiment.start ({start:g}), got {stop:g}")
    elif start is not None and stop is not None and step is not None and step > 0:
        ratio = (stop - start) / step
        n = round(ratio) if math.isfinite(ratio) else 0
        if n < 1 or abs(ratio - n) > _STEP_RTOL * max(n, 1):
            problems.append(
                f"experiment.step = {step:g} does not divide stop - start = {stop - start:g} into an "
                f"integer number of steps ({ratio:.12g}; relative tolerance {_STEP_RTOL:g})"
            )
    algorithm = table.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        problems.append(f"experiment.algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    final_row = table.get("final_row", "step")
    if final_row not in FINAL_ROWS:
        problems.append(f"experiment.final_row must be one of {FINAL_ROWS}, got {final_row!r}")
    record_every = table.get("record_every", 1)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        problems.append(f"experiment.record_every must be an integer >= 1, got {record_every!r}")
    order = table.get("order")
    if order is not None:
        if not isinstance(order, list | tuple) or not all(isinstance(o, str) for o in order):
            problems.append(f"experiment.order must be a list of instance names, got {order!r}")
        else:
            order = tuple(order)
    if problems:
        raise SystemDescriptionError.of(problems)
    return Experiment(stop, step, start, algorithm, order, record_every, final_row)


def _component(
    name: str, table: Mapping[str, Any], base_dir: str | Path | None, placeholders: Mapping[str, str | Path]
) -> Component:
    key = f"components.{name}"
    if not name.isidentifier():
        raise SystemDescriptionError(f"{key}: instance names must be identifiers (letters, digits, _)")
    _check_keys(table, {"fmu", "parameters", "rename", "interface", "solver"}, key + ".")
    fmu = table.get("fmu")
    path = None
    if fmu is not None:
        if not isinstance(fmu, str | Path):
            raise SystemDescriptionError(f"{key}.fmu must be a path string, got {type(fmu).__name__}")
        path = Path(_substitute(str(fmu), placeholders, f"{key}.fmu"))
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
    parameters = dict(_table(table, "parameters", prefix=key + "."))
    for pname, value in parameters.items():
        if not isinstance(value, bool | int | float | str):
            raise SystemDescriptionError(
                f"{key}.parameters.{pname} must be a number, boolean or string, got {type(value).__name__}"
            )
    rename = dict(_table(table, "rename", prefix=key + "."))
    for cname, fname in rename.items():
        if not isinstance(fname, str):
            raise SystemDescriptionError(
                f"{key}.rename.{cname} must be a variable name string, got {fname!r}"
            )
    interface = table.get("interface")
    if interface is not None and interface not in INTERFACES:
        raise SystemDescriptionError(f"{key}.interface must be one of {INTERFACES}, got {interface!r}")
    solver = None
    if "solver" in table:
        if interface == "co-simulation":
            raise SystemDescriptionError(
                f"{key}.solver is for a model-exchange component (the master integrates it), but "
                f'{key}.interface = "co-simulation" (the FMU steps itself); remove one of them'
            )
        solver = _solver(_table(table, "solver", prefix=key + "."), f"{key}.solver")
    return Component(name, path, parameters, rename, interface, solver)


def _solver(table: Mapping[str, Any], key: str) -> Solver:
    problems: list[str] = []
    try:
        _check_keys(table, {f.name for f in dataclasses.fields(Solver)}, key + ".")
    except SystemDescriptionError as exc:
        problems.extend(exc.problems)
    method = table.get("method", Solver.method)
    if method not in SOLVER_METHODS:
        problems.append(f"{key}.method must be one of {SOLVER_METHODS}, got {method!r}")
    values: dict[str, float | None] = {}
    for name in ("max_step", "rtol", "atol"):
        if name not in table:
            values[name] = None
            continue
        try:
            value = _real(table[name], f"{key}.{name}")
        except SystemDescriptionError as exc:
            problems.extend(exc.problems)
            continue
        if value <= 0.0:
            problems.append(f"{key}.{name} must be > 0, got {value:g}")
        elif name == "rtol" and value >= 1.0:
            problems.append(f"{key}.rtol must be < 1 (a relative tolerance), got {value:g}")
        values[name] = value
    if method in FIXED_STEP_METHODS:
        given = [name for name in ("rtol", "atol") if name in table]
        if given:
            problems.append(
                f"{key}: method {method!r} has a fixed step and no error control, so it takes no "
                f"{' and no '.join(given)}; set max_step, or a variable-step method "
                f"({', '.join(m for m in SOLVER_METHODS if m not in FIXED_STEP_METHODS)})"
            )
    if problems:
        raise SystemDescriptionError.of(problems)
    return Solver(method, values.get("max_step"), values.get("rtol"), values.get("atol"))


def _connections(raw: Any) -> Iterable[Connection]:
    if not isinstance(raw, list | tuple):
        raise SystemDescriptionError(f"connections must be a list, got {type(raw).__name__}")
    for i, item in enumerate(raw):
        key = f"connections[{i}]"
        if isinstance(item, str):
            parts = item.split("->")
            if len(parts) != 2:
                raise SystemDescriptionError(f"{key} must look like 'a.x -> b.u', got {item!r}")
            src, dst = parts
        elif isinstance(item, Mapping):
            _check_keys(item, {"from", "to", "factor", "offset", "suppress_unit_conversion"}, key + ".")
            if "from" not in item or "to" not in item:
                raise SystemDescriptionError(f"{key} needs both 'from' and 'to'")
            src, dst = item["from"], item["to"]
            factor = _real(item.get("factor", 1.0), key + ".factor")
            offset = _real(item.get("offset", 0.0), key + ".offset")
            if factor == 0.0:
                raise SystemDescriptionError(
                    f"{key}.factor must be non-zero (a zero factor would disconnect the signal), got 0"
                )
            suppress = item.get("suppress_unit_conversion", False)
            if not isinstance(suppress, bool):
                raise SystemDescriptionError(
                    f"{key}.suppress_unit_conversion must be true or false, got {suppress!r}"
                )
        else:
            raise SystemDescriptionError(f"{key} must be a string or a table, got {type(item).__name__}")
        s_inst, s_var = _split_ref(src, key + ".from")
        d_inst, d_var = _split_ref(dst, key + ".to")
        if isinstance(item, str):
            yield Connection(s_inst, s_var, d_inst, d_var)
        else:
            yield Connection(s_inst, s_var, d_inst, d_var, factor, offset, suppress)


def _split_ref(ref: Any, key: str) -> tuple[str, str]:
    if not isinstance(ref, str):
        raise SystemDescriptionError(f"{key} must be 'instance.variable', got {ref!r}")
    inst, dot, var = ref.strip().partition(".")
    if not dot or not inst or not var:
        raise SystemDescriptionError(f"{key} must be 'instance.variable', got {ref!r}")
    return inst, var


def _check_order(order: tuple[str, ...], names: tuple[str, ...]) -> None:
    problems = [f"unknown instance '{o}'{did_you_mean(o, names)}" for o in order if o not in names]
    problems += [f"'{n}' is missing" for n in names if n not in order]
    problems += [f"'{o}' is listed twice" for o in set(order) if order.count(o) > 1]
    if problems:
        raise SystemDescriptionError("experiment.order must list every instance once: " + "; ".join(problems))


# ----------------------------------------------------------------------------- changing a system


def system_to_dict(system: System) -> dict[str, Any]:
    """The dict form of ``system`` (inverse of :func:`system_from_dict`; FMU paths as stored)."""
    exp = dataclasses.asdict(system.experiment)
    if exp["order"] is None:
        del exp["order"]
    else:
        exp["order"] = list(exp["order"])
    components: dict[str, Any] = {}
    for c in system.components:
        entry: dict[str, Any] = {"parameters": dict(c.parameters), "rename": dict(c.rename)}
        if c.fmu is not None:
            entry["fmu"] = str(c.fmu)
        if c.interface is not None:
            entry["interface"] = c.interface
        if c.solver is not None:
            entry["solver"] = c.solver.to_data()
        components[c.name] = entry
    return {
        "experiment": exp,
        "components": components,
        "connections": [c.to_data() for c in system.connections],
        "record": {"variables": list(system.record)},
    }


def parse_value(text: str) -> Value:
    """Parse an override value: ``true``/``false`` -> bool, then int, then float, else string.

    A value in single or double quotes is always a string (quotes removed).
    """
    s = text.strip()
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def apply_overrides(system: System, overrides: Iterable[str]) -> System:
    """Return a copy of ``system`` with ``instance.name=value`` overrides applied.

    ``instance.name`` sets a parameter of that instance (its existence in the FMU is checked by the
    wiring check). ``experiment.key`` sets an experiment field (``order`` as a comma-separated list).
    """
    return system_from_dict(override_data(system_to_dict(system), overrides))


def override_data(
    data: Mapping[str, Any], overrides: Iterable[str], problems: list[str] | None = None
) -> dict[str, Any]:
    """Apply ``instance.name=value`` overrides to a system dict *before* it is checked.

    So a key given by an override need not be in the file (``experiment.stop``). The dict is copied
    (its tables, not the values). Every bad override is reported: appended to ``problems`` if given
    (the good ones are applied), else raised in one :class:`SystemDescriptionError`.
    """
    found: list[str] = []
    out = dict(data)
    experiment = out.get("experiment", {})
    out["experiment"] = experiment = dict(experiment) if isinstance(experiment, Mapping) else experiment
    comps = out.get("components", {})
    if isinstance(comps, Mapping):
        out["components"] = comps = {
            k: ({**v, "parameters": dict(v.get("parameters", {}))} if _is_table_of_parameters(v) else v)
            for k, v in comps.items()
        }
    for item in overrides:
        target, eq, raw = item.partition("=")
        inst, dot, name = target.strip().partition(".")
        inst, name = inst.strip(), name.strip()
        if not eq or not dot or not inst or not name:
            found.append(f"override {item!r} must look like 'instance.name=value'")
        elif inst == "experiment":
            value: Any = parse_value(raw)
            if name == "order":
                value = [s.strip() for s in raw.split(",") if s.strip()]
            elif name in ("start", "stop", "step") and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if isinstance(experiment, dict):
                experiment[name] = value
        elif isinstance(comps, dict) and inst in comps and _is_table_of_parameters(comps[inst]):
            comps[inst]["parameters"][name] = parse_value(raw)
        elif isinstance(comps, dict) and inst not in comps:
            hint = did_you_mean(inst, (*comps, "experiment"))
            found.append(f"override {item!r}: unknown instance '{inst}'{hint}")
    if found and problems is None:
        raise SystemDescriptionError.of(found)
    if problems is not None:
        problems.extend(found)
    return out


def _is_table_of_parameters(value: Any) -> bool:
    return isinstance(value, Mapping) and isinstance(value.get("parameters", {}), Mapping)


def replace_fmu(system: System, instance: str, fmu: str | Path) -> System:
    """Return a copy of ``system`` in which ``instance`` uses the FMU at ``fmu``."""
    comp = system.component(instance)
    new = dataclasses.replace(comp, fmu=Path(fmu))
    return dataclasses.replace(system, components=tuple(new if c is comp else c for c in system.components))


# ------------------------------------------------------------------------------------- helpers


def _table(
    data: Mapping[str, Any], key: str, *, required: bool = False, prefix: str = ""
) -> Mapping[str, Any]:
    if key not in data:
        if required:
            raise SystemDescriptionError(f"{prefix}{key} is required")
        return {}
    value = data[key]
    if not isinstance(value, Mapping):
        raise SystemDescriptionError(f"{prefix}{key} must be a table, got {type(value).__name__}")
    return value


def _check_keys(table: Mapping[str, Any], allowed: set[str], prefix: str) -> None:
    unknown = [
        f"unknown key {prefix}{key}{did_you_mean(str(key), allowed)}" for key in table if key not in allowed
    ]
    if unknown:
        raise SystemDescriptionError.of(unknown)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _real(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SystemDescriptionError(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SystemDescriptionError(f"{key} must be finite, got {value!r}")
    return float(value)


def _substitute(text: str, placeholders: Mapping[str, str | Path], key: str) -> str:
    def repl(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in placeholders:
            known = ", ".join(sorted(placeholders)) or "none"
            raise SystemDescriptionError(f"{key}: unknown placeholder {{{name}}} (known: {known})")
        return str(placeholders[name])

    return _PLACEHOLDER.sub(repl, text)
