"""The integrators the master advances a model-exchange component with, one communication step at a time.

A model-exchange FMU gives the derivatives of its continuous states at the time, states and inputs the
host sets; the host integrates them. :class:`~orchestrator.model_exchange.ModelExchangeSlave` holds the
inputs over each communication step ``[t, t + h]`` and lets one of these integrators carry the states
across it (the solver of the component's description, :class:`~orchestrator.system.Solver`):

* :class:`RK4`: the classical Runge-Kutta method in ``n = ceil(h / max_step * (1 - 1e-9))`` equal
  sub-steps (one without ``max_step``), each operation in the order of a co-simulation FMU that
  sub-steps the same way (``fmus/c/models/plant.c``, ``rk4``), so that both give the same numbers bit
  for bit. No error control, no root finding: an event indicator that changed sign is seen at the end
  of the step.
* :class:`CVode`: SUNDIALS CVODE as fmpy ships it (``fmpy.sundials``): BDF with Newton iterations on a
  dense difference-quotient Jacobian, error control by ``rtol``/``atol``, root finding on the event
  indicators, never past the end of the step (stop time). It is restarted (``CVodeReInit``) whenever
  the inputs or the states changed since it last stopped: a piecewise-constant input is a
  discontinuity of the right-hand side, and its history is not valid across one.
* :class:`ScipyIVP`: ``scipy.integrate.solve_ivp`` (``"rk45"``: RK45, ``"bdf"``: BDF) over each step,
  error control by ``rtol``/``atol``; like RK4 it leaves the event indicators to the slave, which sees a
  sign change at the end of the step. scipy is imported only when this integrator is made.

Every integrator sees the model through a :class:`ContinuousModel` (derivatives and event indicators at
a time and a state, as addresses of float64 arrays, so that a C solver's vectors are passed without a
copy) and returns how far it came as a :class:`Reached`.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .errors import OrchestratorError
from .system import Solver

__all__ = [
    "RK4",
    "SUBSTEP_RTOL",
    "CVode",
    "ContinuousModel",
    "Integrator",
    "IntegratorError",
    "Reached",
    "ScipyIVP",
    "make_integrator",
    "substep_count",
]

#: the sub-step count of :class:`RK4` is ``ceil(h / max_step * (1 - SUBSTEP_RTOL))``: a step that is
#: a whole multiple of ``max_step`` up to rounding takes that multiple (the co-simulation plant's rule)
SUBSTEP_RTOL = 1e-9
#: the most internal steps CVODE makes in one communication step before it gives up
CVODE_MAX_STEPS = 100_000
_SCIPY_METHODS = {"rk45": "RK45", "bdf": "BDF"}


class IntegratorError(OrchestratorError):
    """An integrator could not carry the states across a step (the message says where and why)."""


class ContinuousModel(Protocol):
    """The right-hand side of a model-exchange FMU: ``nx`` states, ``nz`` event indicators."""

    nx: int
    nz: int

    def derivatives(self, t: float, x: int, dx: int) -> None:
        """Set the time ``t`` [s] and the ``nx`` states at address ``x``; write the derivatives to
        address ``dx`` (float64 arrays). Raises what the FMU's calls raise."""

    def event_indicators(self, t: float, x: int, z: int) -> None:
        """Set the time and the states at address ``x``; write the ``nz`` event indicators to ``z``."""


@dataclass(frozen=True, slots=True)
class Reached:
    """Where an integrator stopped: at time ``t`` [s]; ``event``: because an event indicator crossed
    zero there (located by the integrator), else at the end of the step."""

    t: float
    event: bool = False


class Integrator(Protocol):
    """Carries the states of a :class:`ContinuousModel` across one step with the inputs held."""

    #: whether it locates the zero crossings of the event indicators itself
    locates_events: bool

    def advance(self, model: ContinuousModel, t: float, h: float, x: np.ndarray, restart: bool) -> Reached:
        """Integrate from ``t`` over ``h`` [s], the states ``x`` updated in place; ``restart``: the
        inputs or states changed since the last call (a multistep method starts afresh)."""
        ...

    def close(self) -> None:
        """Release what the integrator holds (idempotent)."""
        ...


def substep_count(h: float, max_step: float | None) -> int:
    """Sub-steps of :class:`RK4` over a step of ``h`` [s]: ``ceil(h / max_step * (1 - 1e-9))``, at
    least 1; 1 without ``max_step``."""
    if max_step is None:
        return 1
    n = math.ceil(h / max_step * (1.0 - SUBSTEP_RTOL))
    return max(1, n)


class RK4:
    """The classical Runge-Kutta method in equal fixed sub-steps (see the module docstring).

    Parameters
    ----------
    nx
        Number of states.
    max_step
        The longest sub-step [s]; None: one sub-step per call.
    """

    locates_events = False

    def __init__(self, nx: int, max_step: float | None) -> None:
        self.max_step = max_step
        self._k = np.zeros((4, nx))  # the four stages' derivatives
        self._y = np.zeros(nx)  # a stage's state
        self._sum = np.zeros(nx)
        self._addresses = tuple(int(row.ctypes.data) for row in self._k)

    def advance(self, model: ContinuousModel, t: float, h: float, x: np.ndarray, restart: bool) -> Reached:
        n = substep_count(h, self.max_step)
        dt = h / n
        half, sixth = 0.5 * dt, dt / 6.0
        a, b, c, d = self._k
        pa, pb, pc, pd = self._addresses
        y, total = self._y, self._sum
        px, py = int(x.ctypes.data), int(y.ctypes.data)
        for i in range(n):
            ti = t + i * dt  # the grid of the sub-steps, never a running sum
            # each operation as the co-simulation plant makes it (plant.c, rk4): x + hh * k, then
            # x + h/6 * (((k1 + 2 k2) + 2 k3) + k4), one rounding per operation
            model.derivatives(ti, px, pa)
            np.multiply(a, half, out=y)
            np.add(x, y, out=y)
            model.derivatives(ti + half, py, pb)
            np.multiply(b, half, out=y)
            np.add(x, y, out=y)
            model.derivatives(ti + half, py, pc)
            np.multiply(c, dt, out=y)
            np.add(x, y, out=y)
            model.derivatives(ti + dt, py, pd)
            np.multiply(b, 2.0, out=total)
            np.add(a, total, out=total)
            np.multiply(c, 2.0, out=y)
            np.add(total, y, out=total)
            np.add(total, d, out=total)
            np.multiply(total, sixth, out=total)
            np.add(x, total, out=x)
        return Reached(t + h)

    def close(self) -> None:
        pass


class CVode:
    """SUNDIALS CVODE through ``fmpy.sundials`` (see the module docstring).

    Parameters
    ----------
    nx, nz
        Number of states and of event indicators.
    rtol
        Relative tolerance.
    atol
        Absolute tolerance of each state.
    max_step
        The longest internal step [s]; None: no limit.
    """

    locates_events = True

    def __init__(self, nx: int, nz: int, rtol: float, atol: Sequence[float], max_step: float | None) -> None:
        from fmpy import sundials as sd
        from fmpy.sundials.libraries import sundials_core, sundials_cvode

        self._sd = sd
        self.nx, self.nz = nx, nz
        self._model: ContinuousModel | None = None
        self._failure: BaseException | None = None
        self._message = ""
        self._started = False
        self._set_stop_time = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double)(
            ("CVodeSetStopTime", sundials_cvode)
        )
        # what fmpy.sundials does not declare: the stop time, and the release of what is made here
        pointer = ctypes.c_void_p
        self._context_free = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(pointer))(
            ("SUNContext_Free", sundials_core)
        )
        self._release = tuple(
            ctypes.CFUNCTYPE(ctypes.c_int if name == "SUNLinSolFree" else None, pointer)(
                (name, sundials_core)
            )
            for name in ("SUNLinSolFree", "SUNMatDestroy", "N_VDestroy")
        )
        self._context = sd.SUNContext()
        self._check(sd.SUNContext_Create(sd.SUN_COMM_NULL, ctypes.byref(self._context)), "SUNContext_Create")
        self._x = sd.N_VNew_Serial(nx, self._context)
        self._abstol = sd.N_VNew_Serial(nx, self._context)
        self.x = np.ctypeslib.as_array(sd.NV_DATA_S(self._x), (nx,))
        np.ctypeslib.as_array(sd.NV_DATA_S(self._abstol), (nx,))[:] = atol
        self._memory = sd.CVodeCreate(sd.CV_BDF, self._context)
        # the callbacks are kept as attributes: C holds pointers to them
        self._rhs = sd.CVRhsFn(self._derivatives)
        self._roots = sd.CVRootFn(self._indicators)
        self._errors = sd.SUNErrHandlerFn(self._error)
        self._check(sd.CVodeInit(self._memory, self._rhs, 0.0, self._x), "CVodeInit")
        self._check(sd.CVodeSVtolerances(self._memory, rtol, self._abstol), "CVodeSVtolerances")
        if nz:
            self._check(sd.CVodeRootInit(self._memory, nz, self._roots), "CVodeRootInit")
            self._check(sd.CVodeSetNoInactiveRootWarn(self._memory), "CVodeSetNoInactiveRootWarn")
        self._matrix = sd.SUNDenseMatrix(nx, nx, self._context)
        self._solver = sd.SUNLinSol_Dense(self._x, self._matrix, self._context)
        self._check(sd.CVodeSetLinearSolver(self._memory, self._solver, self._matrix), "CVodeSetLinearSolver")
        self._check(sd.CVodeSetMaxStep(self._memory, math.inf if max_step is None else max_step), "max step")
        self._check(sd.CVodeSetMaxNumSteps(self._memory, CVODE_MAX_STEPS), "CVodeSetMaxNumSteps")
        # CVODE's failures become the run's error message, not lines on stderr: its own handler (which
        # prints) is replaced by one that keeps the message
        clear = ctypes.CFUNCTYPE(ctypes.c_int, pointer)(("SUNContext_ClearErrHandlers", sundials_core))
        self._check(clear(self._context), "SUNContext_ClearErrHandlers")
        self._check(sd.SUNContext_PushErrHandler(self._context, self._errors, None), "error handler")

    def _check(self, flag: int, call: str) -> None:
        if flag != 0:
            raise IntegratorError(f"CVODE: {call} failed (flag {flag}){self._why()}")

    def _why(self) -> str:
        return f": {self._message}" if self._message else ""

    # -- callbacks from C: never raise (the exception is kept and re-raised after CVode returns)
    def _derivatives(self, t: float, y: Any, ydot: Any, user_data: Any) -> int:
        try:
            x = ctypes.cast(self._sd.NV_DATA_S(y), ctypes.c_void_p).value
            dx = ctypes.cast(self._sd.NV_DATA_S(ydot), ctypes.c_void_p).value
            self._model.derivatives(t, x, dx)  # type: ignore[union-attr]  # set by advance
        except BaseException as exc:
            self._failure = self._failure or exc
            return -1  # unrecoverable: CVode returns at once
        return 0

    def _indicators(self, t: float, y: Any, gout: Any, user_data: Any) -> int:
        try:
            x = ctypes.cast(self._sd.NV_DATA_S(y), ctypes.c_void_p).value
            z = ctypes.cast(gout, ctypes.c_void_p).value
            self._model.event_indicators(t, x, z)  # type: ignore[union-attr]
        except BaseException as exc:
            self._failure = self._failure or exc
            return -1
        return 0

    def _error(self, line: int, function: bytes, file: bytes, message: bytes, code: int, *_: Any) -> None:
        self._message = (
            f"{(function or b'').decode(errors='replace')}: {(message or b'').decode(errors='replace')}"
        )

    def advance(self, model: ContinuousModel, t: float, h: float, x: np.ndarray, restart: bool) -> Reached:
        sd = self._sd
        self._model, self._failure, self._message = model, None, ""
        end = t + h
        if restart or not self._started:
            self.x[:] = x
            self._check(sd.CVodeReInit(self._memory, t, self._x), "CVodeReInit")
            self._started = True
        self._check(self._set_stop_time(self._memory, end), "CVodeSetStopTime")
        reached = sd.realtype(0.0)
        flag = sd.CVode(self._memory, end, self._x, ctypes.byref(reached), sd.CV_NORMAL)
        if self._failure is not None:
            self._started = False
            raise self._failure
        if flag < 0:
            self._started = False
            raise IntegratorError(f"CVODE failed over [{t:.9g}, {end:.9g}] s (flag {flag}){self._why()}")
        x[:] = self.x
        event = flag == sd.CV_ROOT_RETURN
        return Reached(reached.value if event else end, event)

    def close(self) -> None:
        if getattr(self, "_memory", None) is None:
            return
        sd = self._sd
        sd.CVodeFree(ctypes.byref(ctypes.c_void_p(self._memory)))
        self._memory = None
        free_solver, destroy_matrix, destroy_vector = self._release
        free_solver(self._solver)
        destroy_matrix(self._matrix)
        destroy_vector(self._x)
        destroy_vector(self._abstol)
        self._context_free(ctypes.byref(self._context))

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # at interpreter exit fmpy's libraries may be gone already
            pass


class ScipyIVP:
    """``scipy.integrate.solve_ivp`` over each step (see the module docstring).

    Parameters
    ----------
    method
        ``"rk45"`` or ``"bdf"``.
    nx
        Number of states.
    rtol
        Relative tolerance.
    atol
        Absolute tolerance of each state.
    max_step
        The longest internal step [s]; None: no limit.
    """

    # solve_ivp's terminal events stop on either side of a zero crossing (its root finder's tolerance),
    # so that a crossing stopped just before is found again at once after the event; the crossings
    # are therefore seen at the end of the step, as RK4 sees them
    locates_events = False

    def __init__(
        self, method: str, nx: int, rtol: float, atol: Sequence[float], max_step: float | None
    ) -> None:
        from scipy.integrate import solve_ivp

        self._solve = solve_ivp
        self.method = _SCIPY_METHODS[method]
        self.nx = nx
        self.rtol, self.atol = rtol, np.array(atol, dtype=float)
        self.max_step = math.inf if max_step is None else max_step
        self._model: ContinuousModel | None = None
        self._state = np.zeros(nx)

    def _derivatives(self, t: float, y: np.ndarray) -> np.ndarray:
        self._state[:] = y
        dx = np.empty(self.nx)
        self._model.derivatives(t, int(self._state.ctypes.data), int(dx.ctypes.data))  # type: ignore[union-attr]
        return dx

    def advance(self, model: ContinuousModel, t: float, h: float, x: np.ndarray, restart: bool) -> Reached:
        self._model = model
        end = t + h
        solution = self._solve(
            self._derivatives,
            (t, end),
            x,
            method=self.method,
            rtol=self.rtol,
            atol=self.atol,
            max_step=self.max_step,
        )
        if solution.status < 0:
            raise IntegratorError(
                f"scipy solve_ivp ({self.method}) failed over [{t:.9g}, {end:.9g}] s: {solution.message}"
            )
        x[:] = solution.y[:, -1]
        return Reached(end)

    def close(self) -> None:
        pass


def make_integrator(solver: Solver, nx: int, nz: int, nominals: Sequence[float]) -> Integrator:
    """The integrator of ``solver`` for a model of ``nx`` states (their ``nominals``) and ``nz`` event
    indicators; the absolute tolerance defaults to ``rtol`` times each nominal."""
    if solver.method == "rk4":
        return RK4(nx, solver.max_step)
    rtol = solver.relative_tolerance
    atol = [solver.atol] * nx if solver.atol is not None else [rtol * abs(v) for v in nominals]
    if solver.method == "cvode":
        return CVode(nx, nz, rtol, atol, solver.max_step)
    if solver.method in _SCIPY_METHODS:
        return ScipyIVP(solver.method, nx, rtol, atol, solver.max_step)
    raise IntegratorError(f"unknown integration method {solver.method!r}")
