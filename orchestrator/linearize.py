"""The linearisation of an FMI 2.0 Model Exchange FMU at an operating point, from its exact derivatives.

For ``der(x) = f(x, u)``, ``y = g(x, u)`` (states x, inputs u, outputs y, as the FMU's modelDescription.xml
declares them) :func:`linearize` returns, at the operating point (x0, u0)::

    A = df/dx,  B = df/du,  C = dg/dx,  D = dg/du

each column from one ``fmi2GetDirectionalDerivative`` call (the seed 1 on one known, every unknown at
once): no finite differences, so the matrices carry the digits of the FMU's own derivative code. The
FMU is instantiated for Model Exchange and initialised with the parameters and inputs given; in
continuous-time mode its states are set to the point, and one event iteration follows there (FMI 2.0
sections 3.2.1, 3.2.3), so that what an FMU samples at events (inputs it holds, the checks of its
domain) it samples at the operating point. The derivatives are then those of continuous-time mode: an
output that holds an input sampled at the last event does not depend on the input directly.

Names and units come from the model description (:mod:`.interface`): the states are the variables the
``Derivatives`` of the ModelStructure are the derivatives of, in that order (the order of
``fmi2GetContinuousStates``), the inputs the Real variables of causality ``input``, the outputs the Real
``Outputs`` of the ModelStructure. An output that is a state (the same value reference) is the state
itself: its row of C is a unit row and its row of D zero, without asking the FMU.

This module knows nothing of a particular model.
"""

from __future__ import annotations

import contextlib
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import LinearizationError, LogMessage, did_you_mean
from .interface import FMUInterface, FMUVariable, fmu_interface
from .system import Value

__all__ = ["LinearVariables", "Linearization", "OperatingPoint", "linear_variables", "linearize"]

#: rounds of fmi2NewDiscreteStates accepted before continuous-time mode (an FMU needing more is refused)
MAX_EVENT_ITERATIONS = 1000
#: log messages of the FMU kept for an error message
LOG_SHOWN = 8
#: the instance name the FMU is given
INSTANCE_NAME = "linearize"


@dataclass(frozen=True)
class OperatingPoint:
    """Where a linearisation is taken: the values the FMU held when its derivatives were asked.

    Attributes
    ----------
    time
        The model time [s] (``fmi2SetupExperiment`` start time and ``fmi2SetTime``).
    states
        Every state by name, as the FMU returned it (``fmi2GetContinuousStates``), in state order.
    inputs
        Every Real input by name, as the FMU returned it (``fmi2GetReal``): the values given, the
        others at the values the FMU gave them.
    parameters
        The parameters set before initialisation (the others kept their start values).
    """

    time: float
    states: Mapping[str, float]
    inputs: Mapping[str, float]
    parameters: Mapping[str, Value] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Linearization:
    """The linear model ``dx/dt = A dx + B du``, ``dy = C dx + D du`` of an FMU around an operating point.

    Attributes
    ----------
    A, B, C, D
        ``d der(x)/dx`` (nx x nx), ``d der(x)/du`` (nx x nu), ``dy/dx`` (ny x nx), ``dy/du`` (ny x nu),
        read-only float arrays; entry ``[i, j]`` in unit(row i)/unit(column j) (``units``).
    states, inputs, outputs
        The names of x, u and y, in the order of the rows and columns.
    derivative_names
        The names of der(x), one per state (the rows of A and B).
    units
        The declared unit of every state, input, output and derivative name (None: not declared).
    eigenvalues
        The eigenvalues of A [1/s when time is in s], sorted by real part, then imaginary part.
    point
        The operating point.
    derivatives, output_values
        der(x) and y at the operating point (read-only); der(x) = 0 at an equilibrium.
    fmu
        The FMU file.
    model_name
        Its ``modelName``.
    label
        Where the operating point comes from, in words ("" when given as numbers).
    warnings
        What the FMU logged with status warning while it was set to the point and differentiated (e.g. an
        input it clipped: the matrices then hold for the clipped value).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    derivative_names: tuple[str, ...]
    units: Mapping[str, str | None]
    eigenvalues: np.ndarray
    point: OperatingPoint
    derivatives: np.ndarray
    output_values: np.ndarray
    fmu: Path
    model_name: str
    label: str = ""
    warnings: tuple[str, ...] = ()

    def submatrix(self, rows: Sequence[str], columns: Sequence[str]) -> np.ndarray:
        """The entries of ``[[A, B], [C, D]]`` by name: ``rows`` among :attr:`derivative_names` and
        :attr:`outputs`, ``columns`` among :attr:`states` and :attr:`inputs` (a new array).

        Raises
        ------
        LinearizationError
            A name that is not a row or not a column.
        """
        full = np.block([[self.A, self.B], [self.C, self.D]])
        down, across = [*self.derivative_names, *self.outputs], [*self.states, *self.inputs]
        for names, known, what in (
            (rows, down, "row (a der(x) or an output)"),
            (columns, across, "column (a state or an input)"),
        ):
            for name in names:
                if name not in known:
                    raise LinearizationError(
                        f"{name!r} is not a {what}{did_you_mean(name, known, 'the names')}"
                    )
        return full[np.ix_([down.index(r) for r in rows], [across.index(c) for c in columns])]

    def to_dict(self) -> dict[str, Any]:
        """The linearisation as plain JSON data: names, units, the four matrices as nested lists,
        the eigenvalues as ``[real, imag]`` pairs and the operating point."""
        return {
            "model_name": self.model_name,
            "fmu": str(self.fmu),
            "label": self.label,
            "time": self.point.time,
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "derivative_names": list(self.derivative_names),
            "units": dict(self.units),
            "operating_point": {
                "states": dict(self.point.states),
                "inputs": dict(self.point.inputs),
                "parameters": dict(self.point.parameters),
            },
            "derivatives": self.derivatives.tolist(),
            "output_values": self.output_values.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
            "warnings": list(self.warnings),
        }

    def __str__(self) -> str:
        lines = [f"linearisation of {self.model_name} ({self.fmu.name}) at t = {self.point.time:.9g} s"]
        if self.label:
            lines.append(f"  operating point: {self.label}")
        lines.append("  states:  " + self._values(self.point.states))
        lines.append("  inputs:  " + (self._values(self.point.inputs) or "none"))
        if self.point.parameters:
            lines.append("  parameters set: " + self._values(self.point.parameters))
        named = dict(zip(self.derivative_names, self.derivatives.tolist(), strict=True))
        lines.append("  der(x):  " + (self._values(named) or "none"))
        lines.extend(f"  the FMU warned: {w}" for w in self.warnings)
        for title, matrix, rows, columns in (
            ("A = d der(x)/dx", self.A, self.derivative_names, self.states),
            ("B = d der(x)/du", self.B, self.derivative_names, self.inputs),
            ("C = dy/dx", self.C, self.outputs, self.states),
            ("D = dy/du", self.D, self.outputs, self.inputs),
        ):
            lines.append("")
            lines.extend(self._matrix(title, matrix, rows, columns))
        lines.append("")
        lines.append("eigenvalues of A [1/s]:")
        # a complex pair once, as re ± im j (its member with the negative imaginary part is not shown)
        lines.extend(f"  {describe_eigenvalue(e)}" for e in self.eigenvalues if e.imag >= 0.0)
        if not len(self.eigenvalues):
            lines.append("  none (no states)")
        return "\n".join(lines)

    def _label(self, name: str) -> str:
        unit = self.units.get(name)
        return f"{name} [{unit}]" if unit else name

    def _values(self, values: Mapping[str, Any]) -> str:
        shown = []
        for name, value in values.items():
            text = f"{value:.9g}" if isinstance(value, float) else str(value)
            unit = self.units.get(name)
            shown.append(f"{name} = {text}" + (f" {unit}" if unit else ""))
        return ", ".join(shown)

    def _matrix(
        self, title: str, matrix: np.ndarray, rows: Sequence[str], columns: Sequence[str]
    ) -> list[str]:
        if not rows or not columns:
            return [f"{title}: empty ({len(rows)} x {len(columns)})"]
        heads = [self._label(c) for c in columns]
        names = [self._label(r) for r in rows]
        cells = [[f"{v:.6g}" for v in row] for row in matrix.tolist()]
        width = max(max(map(len, heads)), max(len(c) for row in cells for c in row))
        first = max(map(len, names))
        out = [f"{title}:", " " * (first + 2) + "".join("  " + h.rjust(width) for h in heads)]
        for name, row in zip(names, cells, strict=True):
            out.append(f"  {name.ljust(first)}" + "".join("  " + c.rjust(width) for c in row))
        return out


def describe_eigenvalue(value: complex) -> str:
    """One eigenvalue in words: the value, and for a complex one (one with a positive imaginary part
    stands for the pair, shown with ``±``) its natural frequency and damping ratio; for a real one its
    time constant."""
    re, im = float(value.real), float(value.imag)
    if im > 0.0:
        wn = math.hypot(re, im)
        return f"{re:.6g} ± {im:.6g}j  (natural frequency {wn:.6g} rad/s, damping ratio {-re / wn:.3g})"
    if im < 0.0:
        return f"{re:.6g} - {-im:.6g}j"
    if re == 0.0:
        return f"{re:.6g}  (an integrator)"
    kind = "decays" if re < 0 else "grows"
    return f"{re:.6g}  ({kind} with time constant {1.0 / abs(re):.6g} s)"


@dataclass(frozen=True)
class LinearVariables:
    """The variables of an FMU's linearisation, read from its model description (:func:`linear_variables`).

    Attributes
    ----------
    states, derivatives, inputs, outputs
        The variables of x, der(x), u and y, in the order of the linearisation's rows and columns.
    parameters
        The variables a parameter of the operating point may name, by name.
    """

    states: tuple[FMUVariable, ...]
    derivatives: tuple[FMUVariable, ...]
    inputs: tuple[FMUVariable, ...]
    outputs: tuple[FMUVariable, ...]
    parameters: Mapping[str, FMUVariable]


def linear_variables(path: str | Path) -> LinearVariables:
    """The states, derivatives, inputs, outputs and parameters of the FMU at ``path`` for
    :func:`linearize`, checking that it can be linearised (nothing is loaded).

    Raises
    ------
    FMULoadError
        No FMU at ``path``.
    LinearizationError
        Not an FMI 2.0 FMU with Model Exchange and ``providesDirectionalDerivative="true"``, or a
        ModelStructure whose derivative or output is not a declared Real variable.
    """
    path = Path(path)
    interface = fmu_interface(path)
    me = interface.model_exchange
    if interface.fmi_version != "2.0" or me is None:
        kinds = " and ".join(interface.kinds) or "no interface"
        raise LinearizationError(
            f"{path}: an FMI {interface.fmi_version} FMU with {kinds}; a linearisation needs an FMI 2.0 "
            "FMU with Model Exchange (its states and their derivatives)"
        )
    if not me.provides_directional_derivative:
        raise LinearizationError(
            f"{path}: its Model Exchange interface does not provide directional derivatives "
            '(providesDirectionalDerivative="true"), from which the matrices are built'
        )
    variables = interface.variables
    derivatives, states = [], []
    for unknown in interface.derivatives:
        derivative = variables[unknown.name]
        if derivative.type != "Real" or derivative.derivative is None:
            raise LinearizationError(
                f"{path}: the ModelStructure lists {unknown.name!r} among the Derivatives, but it is not "
                "the derivative of a declared Real variable"
            )
        derivatives.append(derivative)
        states.append(variables[derivative.derivative])
    inputs = [v for v in variables.values() if v.causality == "input" and v.type == "Real"]
    outputs = [variables[u.name] for u in interface.outputs if variables[u.name].type == "Real"]
    parameters = {v.name: v for v in variables.values() if v.causality == "parameter"}
    unreferenced = [v.name for v in (*states, *derivatives, *inputs, *outputs) if v.value_reference is None]
    if unreferenced:
        raise LinearizationError(f"{path}: {unreferenced[0]!r} has no valueReference")
    return LinearVariables(tuple(states), tuple(derivatives), tuple(inputs), tuple(outputs), parameters)


def linearize(
    fmu: str | Path,
    states: Sequence[float] | Mapping[str, float] | None = None,
    inputs: Sequence[float] | Mapping[str, float] | None = None,
    parameters: Mapping[str, Value] | None = None,
    *,
    time: float = 0.0,
    label: str = "",
) -> Linearization:
    """A, B, C, D of an FMI 2.0 Model Exchange FMU at an operating point, from its directional derivatives.

    Parameters
    ----------
    fmu
        The FMU file (FMI 2.0, Model Exchange with ``providesDirectionalDerivative="true"``).
    states
        The state vector x0, in the order of the FMU's states (:func:`linear_variables`), or some
        states by name; the states not given keep the values the FMU has after initialisation.
    inputs
        The Real inputs u0, all in declaration order, or some by name; the others keep their values.
    parameters
        Parameters set before initialisation, by name (the others keep their start values).
    time
        The model time of the point [s].
    label
        Where the point comes from, in words (kept in :attr:`Linearization.label`).

    Returns
    -------
    Linearization
        The matrices, names, units, eigenvalues of A, and the operating point as the FMU held it.

    Raises
    ------
    FMULoadError
        No FMU at ``fmu``, or its binary cannot be loaded.
    LinearizationError
        The FMU cannot be linearised (:func:`linear_variables`); a name that is not a state, a Real
        input or a parameter of the FMU; a vector of the wrong length; a value that is not finite or not
        of the variable's type; a call the FMU refused or a derivative it answered that is not finite
        (the message quotes the FMU's last log messages).
    """
    path = Path(fmu)
    found = linear_variables(path)
    time = _finite_number("time", time)
    state_values = _vector("state", states, found.states, path)
    input_values = _vector("input", inputs, found.inputs, path)
    parameter_values = _parameters(parameters or {}, found, path)
    interface = fmu_interface(path)
    given_inputs = [found.inputs[i] for i in input_values], list(input_values.values())
    with _ModelExchange(path, interface) as model:
        model.start(time, parameter_values, found.parameters, *given_inputs)
        x = model.states(len(found.states))
        for position, value in state_values.items():
            x[position] = value
        model.set_states(x)
        model.event(*given_inputs, "at the operating point")
        x = model.states(len(found.states))
        u = model.get_reals(found.inputs)
        derivatives = model.derivatives(len(found.states))
        y = model.get_reals(found.outputs)
        A, B, C, D = _jacobians(model, found)
    names = [v.name for v in (*found.states, *found.derivatives, *found.inputs, *found.outputs)]
    variables = {v.name: v for v in (*found.states, *found.derivatives, *found.inputs, *found.outputs)}
    units = {name: variables[name].unit or interface.declared(variables[name], "unit") for name in names}
    checks = (("der(x)", derivatives), ("the outputs", y), ("A", A), ("B", B), ("C", C), ("D", D))
    for what, values in checks:
        if not np.all(np.isfinite(values)):
            raise LinearizationError(
                f"{path}: the FMU answered values of {what} that are not finite: {values}"
            )
    point = OperatingPoint(
        time,
        {v.name: float(x[i]) for i, v in enumerate(found.states)},
        {v.name: float(u[i]) for i, v in enumerate(found.inputs)},
        dict(parameter_values),
    )
    eigenvalues = np.sort_complex(np.linalg.eigvals(A)) if len(A) else np.zeros(0, dtype=complex)
    return Linearization(
        *(_frozen(m) for m in (A, B, C, D)),
        states=tuple(v.name for v in found.states),
        inputs=tuple(v.name for v in found.inputs),
        outputs=tuple(v.name for v in found.outputs),
        derivative_names=tuple(v.name for v in found.derivatives),
        units=units,
        eigenvalues=_frozen(eigenvalues),
        point=point,
        derivatives=_frozen(np.asarray(derivatives, dtype=float)),
        output_values=_frozen(np.asarray(y, dtype=float)),
        fmu=path,
        model_name=interface.model_name,
        label=label,
        warnings=tuple(m.message for m in model.log if m.status == "WARNING"),
    )


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array)
    array.setflags(write=False)
    return array


def _finite_number(what: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise LinearizationError(f"{what} = {value!r}: give a finite number")
    number = float(value)
    if not math.isfinite(number):
        raise LinearizationError(f"{what} = {value!r}: give a finite number")
    return number


def _vector(
    kind: str,
    given: Sequence[float] | Mapping[str, float] | None,
    variables: Sequence[FMUVariable],
    path: Path,
) -> dict[int, float]:
    """The values of ``given`` by position among ``variables`` (``kind``: "state" or "input")."""
    if given is None:
        return {}
    names = [v.name for v in variables]
    if isinstance(given, Mapping):
        out = {}
        for name, value in given.items():
            if name not in names:
                hint = did_you_mean(str(name), names, f"its {kind}s") if names else f" (it has no {kind}s)"
                article = "an" if kind[0] in "aeiou" else "a"
                raise LinearizationError(f"{name!r} is not {article} {kind} of {path.name}{hint}")
            out[names.index(name)] = _finite_number(f"{kind} {name}", value)
        return out
    if isinstance(given, str | bytes):
        raise LinearizationError(f"{kind}s = {given!r}: give a sequence of numbers or a mapping by name")
    values = list(given)
    if len(values) != len(names):
        raise LinearizationError(
            f"{len(values)} {kind} value(s) given; {path.name} has {len(names)} {kind}(s): "
            f"{', '.join(names) or 'none'}"
        )
    return {i: _finite_number(f"{kind} {names[i]}", v) for i, v in enumerate(values)}


def _parameters(given: Mapping[str, Value], found: LinearVariables, path: Path) -> dict[str, Value]:
    """The parameters, each checked against its declared type."""
    out: dict[str, Value] = {}
    for name, value in given.items():
        variable = found.parameters.get(name)
        if variable is None:
            hint = did_you_mean(str(name), found.parameters, "its parameters")
            raise LinearizationError(f"{name!r} is not a parameter of {path.name}{hint}")
        if variable.type == "Real":
            out[name] = _finite_number(f"parameter {name}", value)
        elif variable.type in ("Integer", "Enumeration"):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise LinearizationError(f"parameter {name} = {value!r}: give an integer")
            out[name] = int(value)
        elif variable.type == "Boolean":
            if not isinstance(value, bool | np.bool_):
                raise LinearizationError(f"parameter {name} = {value!r}: give True or False")
            out[name] = bool(value)
        else:
            if not isinstance(value, str):
                raise LinearizationError(f"parameter {name} = {value!r}: give a string")
            out[name] = value
    return out


def _jacobians(model: _ModelExchange, found: LinearVariables) -> tuple[np.ndarray, ...]:
    """A, B, C, D: one directional derivative per known (a state, then an input), every unknown at once;
    an output that is a state is that state (unit row of C, zero row of D)."""
    state_refs = [int(v.value_reference or 0) for v in found.states]
    aliased = {i: state_refs.index(int(v.value_reference or 0)) for i, v in enumerate(found.outputs)
               if v.value_reference in state_refs}  # fmt: skip
    asked = [i for i in range(len(found.outputs)) if i not in aliased]
    unknowns = [int(v.value_reference or 0) for v in found.derivatives]
    unknowns += [int(found.outputs[i].value_reference or 0) for i in asked]
    nx, nu, ny = len(found.states), len(found.inputs), len(found.outputs)
    columns = []
    for known in (*found.states, *found.inputs):
        columns.append(model.directional_derivative(unknowns, int(known.value_reference or 0), known.name))
    jacobian = np.array(columns, dtype=float).T.reshape(len(unknowns), nx + nu)
    A, B = jacobian[:nx, :nx], jacobian[:nx, nx:]
    C, D = np.zeros((ny, nx)), np.zeros((ny, nu))
    for row, i in enumerate(asked):
        C[i], D[i] = jacobian[nx + row, :nx], jacobian[nx + row, nx:]
    for i, state in aliased.items():
        C[i, state] = 1.0
    return A, B, C, D


class _ModelExchange:
    """One Model Exchange instance of an FMU through fmpy, with its log kept; every failed call raises
    :class:`LinearizationError` naming the call and quoting the log. A context manager: the instance is
    freed and its unpacked folder removed on exit."""

    def __init__(self, path: Path, interface: FMUInterface) -> None:
        self.path = path
        self.interface = interface
        self.log: list[LogMessage] = []
        self._model: Any = None
        self._unzip: str | None = None
        self._instantiated = False

    def __enter__(self) -> _ModelExchange:
        from fmpy import extract
        from fmpy.fmi2 import FMU2Model

        from .errors import FMULoadError

        me = self.interface.model_exchange
        if me is None:  # linear_variables refuses such an FMU before this
            raise LinearizationError(f"{self.path}: no Model Exchange interface")
        self._unzip = extract(str(self.path))
        try:
            self._model = FMU2Model(
                guid=self.interface.guid,
                unzipDirectory=self._unzip,
                modelIdentifier=me.model_identifier,
                instanceName=INSTANCE_NAME,
            )
        except Exception as exc:  # fmpy: a missing or unloadable shared library
            self._remove_unzipped()
            raise FMULoadError(f"{self.path}: {exc}") from exc
        self._callbacks = self._make_callbacks()
        self._call("fmi2Instantiate", self._model.instantiate, loggingOn=True, callbacks=self._callbacks)
        self._instantiated = True
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self._model is not None and self._instantiated:
                with contextlib.suppress(Exception):  # after a failure terminate may be refused
                    self._model.terminate()
                with contextlib.suppress(Exception):
                    self._model.freeInstance()
        finally:
            self._model = None
            self._remove_unzipped()

    def _remove_unzipped(self) -> None:
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None

    def _make_callbacks(self) -> Any:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
            with contextlib.suppress(Exception):  # never let an exception cross the C boundary
                self.log.append(
                    LogMessage.of_code(
                        (instance or b"").decode(errors="replace"),
                        status,
                        (category or b"").decode(errors="replace"),
                        (message or b"").decode(errors="replace").rstrip(),
                    )
                )

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return callbacks

    def _call(self, call: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # fmpy's FMICallException (a status), or its "Failed to instantiate"
            status = getattr(exc, "status", None)
            said = f"returned status {status}" if status is not None else f"failed ({exc})"
            raise LinearizationError(f"{self.path.name}: {call} {said}{self._log_text()}") from exc

    # -- the calls of a linearisation ----------------------------------------------------------
    def start(
        self,
        time: float,
        parameters: Mapping[str, Value],
        declared: Mapping[str, FMUVariable],
        inputs: Sequence[FMUVariable],
        values: Sequence[float],
    ) -> None:
        """setupExperiment, the parameters, initialisation with the inputs, the event iteration,
        continuous-time mode at ``time``."""
        m = self._model
        self._call("fmi2SetupExperiment", m.setupExperiment, startTime=time)
        for name, value in parameters.items():
            variable = declared[name]
            setter = {
                "Real": m.setReal,
                "Integer": m.setInteger,
                "Enumeration": m.setInteger,
                "Boolean": m.setBoolean,
                "String": m.setString,
            }[variable.type]
            self._call(f"fmi2Set{variable.type} ({name})", setter, [variable.value_reference], [value])
        self._call("fmi2EnterInitializationMode", m.enterInitializationMode)
        self.set_reals(inputs, values)  # the initial equations see the point's inputs
        self._call("fmi2ExitInitializationMode", m.exitInitializationMode)
        self._settle(inputs, values, "at initialisation")
        self._call("fmi2SetTime", m.setTime, time)

    def event(self, inputs: Sequence[FMUVariable], values: Sequence[float], when: str) -> None:
        """An event at the current states: event mode, the inputs, the event iteration, back to
        continuous-time mode (what an FMU samples at events, it samples at the operating point)."""
        self._call("fmi2EnterEventMode", self._model.enterEventMode)
        self._settle(inputs, values, when)

    def _settle(self, inputs: Sequence[FMUVariable], values: Sequence[float], when: str) -> None:
        """In event mode: the inputs, fmi2NewDiscreteStates until no new one is needed (FMI 2.0 section
        3.2.3), then continuous-time mode."""
        m = self._model
        self.set_reals(inputs, values)
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, *_ = self._call("fmi2NewDiscreteStates", m.newDiscreteStates)
            if terminate:
                raise LinearizationError(
                    f"{self.path.name}: the FMU asked to terminate the simulation {when}{self._log_text()}"
                )
            if not needed:
                break
        else:
            raise LinearizationError(
                f"{self.path.name}: the event iteration {when} did not settle in "
                f"{MAX_EVENT_ITERATIONS} rounds of fmi2NewDiscreteStates"
            )
        self._call("fmi2EnterContinuousTimeMode", m.enterContinuousTimeMode)

    def _log_text(self) -> str:
        """``; the FMU's log: ...`` with its last messages (those above OK first), or ""."""
        shown = [m for m in self.log if m.status != "OK"][-LOG_SHOWN:] or self.log[-LOG_SHOWN:]
        return "; the FMU's log:" + "".join(f"\n    {m}" for m in shown) if shown else ""

    def states(self, n: int) -> np.ndarray:
        from fmpy.fmi2 import fmi2Real

        buffer = (fmi2Real * n)()
        if n:
            self._call("fmi2GetContinuousStates", self._model.getContinuousStates, buffer, n)
        return np.array(buffer[:], dtype=float)

    def set_states(self, x: np.ndarray) -> None:
        from fmpy.fmi2 import fmi2Real

        if len(x):
            buffer = (fmi2Real * len(x))(*x.tolist())
            self._call("fmi2SetContinuousStates", self._model.setContinuousStates, buffer, len(x))

    def derivatives(self, n: int) -> np.ndarray:
        from fmpy.fmi2 import fmi2Real

        buffer = (fmi2Real * n)()
        if n:
            self._call("fmi2GetDerivatives", self._model.getDerivatives, buffer, n)
        return np.array(buffer[:], dtype=float)

    def set_reals(self, variables: Sequence[FMUVariable], values: Sequence[float]) -> None:
        if variables:
            refs = [int(v.value_reference or 0) for v in variables]
            names = ", ".join(v.name for v in variables)
            self._call(f"fmi2SetReal ({names})", self._model.setReal, refs, list(values))

    def get_reals(self, variables: Sequence[FMUVariable]) -> np.ndarray:
        if not variables:
            return np.zeros(0)
        refs = [int(v.value_reference or 0) for v in variables]
        return np.array(self._call("fmi2GetReal", self._model.getReal, refs), dtype=float)

    def directional_derivative(self, unknowns: Sequence[int], known: int, name: str) -> list[float]:
        if not unknowns:
            return []
        return list(
            self._call(
                f"fmi2GetDirectionalDerivative (known {name})",
                self._model.getDirectionalDerivative,
                list(unknowns),
                [known],
                [1.0],
            )
        )
