"""Model-exchange components in the system description, and the fixed-step integrator without an FMU."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from softarm.orchestrator.errors import SystemDescriptionError
from softarm.orchestrator.integrators import RK4, substep_count
from softarm.orchestrator.system import (
    DEFAULT_RTOL,
    INTERFACES,
    SOLVER_METHODS,
    Solver,
    loads_system,
    system_from_dict,
    system_to_dict,
)
from softarm.plant import simulate
from softarm.plant.parameters import ArmParameters

HEAD = """
[experiment]
stop = 1.0
step = 1e-3

[components.plant]
fmu = "plant.fmu"
"""


def _plant(extra: str):
    return loads_system(HEAD + extra).component("plant")


def test_interface_and_solver_are_read_and_written_back() -> None:
    comp = _plant(
        'interface = "model-exchange"\n[components.plant.solver]\nmethod = "rk4"\nmax_step = 2.5e-4\n'
    )
    assert comp.interface == "model-exchange"
    assert comp.solver == Solver("rk4", max_step=2.5e-4)
    assert comp.solver.fixed_step
    system = loads_system(HEAD + '[components.plant.solver]\nmethod = "cvode"\nrtol = 1e-10\natol = 1e-12\n')
    assert system.component("plant").interface is None  # chosen from the FMU's interfaces when it runs
    assert system.component("plant").solver == Solver("cvode", rtol=1e-10, atol=1e-12)
    assert system_from_dict(system_to_dict(system)) == system  # round trip: the same description
    # no tolerance given: the documented default (what the integrator is given)
    assert Solver("rk45").relative_tolerance == DEFAULT_RTOL


@pytest.mark.parametrize(
    ("extra", "messages"),
    [
        (
            'interface = "me"\n',
            [f"components.plant.interface must be one of {INTERFACES}, got 'me'"],
        ),
        (
            '[components.plant.solver]\nmethod = "euler"\n',
            [f"components.plant.solver.method must be one of {SOLVER_METHODS}, got 'euler'"],
        ),
        (
            '[components.plant.solver]\nmethod = "rk4"\nrtol = 1e-6\n',
            [
                "components.plant.solver: method 'rk4' has a fixed step and no error control, so it takes "
                "no rtol"
            ],
        ),
        (
            '[components.plant.solver]\nmethod = "cvode"\nrtol = 2\natol = -1\nmax_step = "x"\n',
            [
                "components.plant.solver.rtol must be < 1 (a relative tolerance), got 2",
                "components.plant.solver.atol must be > 0, got -1",
                "components.plant.solver.max_step must be a number, got 'x'",
            ],
        ),
        (
            '[components.plant.solver]\nmethod = "cvode"\nrelative_tolerance = 1e-6\n',
            ["unknown key components.plant.solver.relative_tolerance"],
        ),
        (
            'interface = "co-simulation"\n[components.plant.solver]\nmethod = "rk4"\n',
            [
                "components.plant.solver is for a model-exchange component (the master integrates it), but "
                'components.plant.interface = "co-simulation"'
            ],
        ),
    ],
)
def test_bad_solver_descriptions_name_the_key_and_the_allowed_values(extra: str, messages: list[str]) -> None:
    with pytest.raises(SystemDescriptionError) as info:
        loads_system(HEAD + extra)
    for message in messages:
        assert any(p.startswith(message) for p in info.value.problems), (message, info.value.problems)
    assert len(info.value.problems) == len(messages)  # every problem once, nothing else


@pytest.mark.parametrize(
    ("h", "h_max"),
    [(1e-3, 1e-3), (1e-3, 2.5e-4), (1e-3, 3e-4), (0.0010000000000012221, 1e-3), (1e-3, 1.0), (0.01, 1e-7)],
)
def test_substep_rule_is_the_plants(h: float, h_max: float) -> None:
    # the same rule, written twice: the plant's (plant/simulate.py) and the integrator's
    assert substep_count(h, h_max) == simulate.substep_count(h, h_max)
    assert substep_count(h, None) == 1


class _PythonPlant:
    """The arm's state derivative (plant/simulate.py) as a model-exchange right-hand side, with the
    pressures and torques held."""

    nz = 0

    def __init__(self, P: tuple[float, ...], tau: tuple[float, float], arm: ArmParameters) -> None:
        self.nx, self.P, self.tau, self.arm = 4, P, tau, arm
        self.calls = 0

    def derivatives(self, t: float, x: int, dx: int) -> None:
        state = np.ctypeslib.as_array(ctypes.cast(x, ctypes.POINTER(ctypes.c_double)), (4,))
        out = np.ctypeslib.as_array(ctypes.cast(dx, ctypes.POINTER(ctypes.c_double)), (4,))
        out[:] = simulate.state_derivative(state.copy(), self.P, self.tau, self.arm)
        self.calls += 1


@pytest.mark.parametrize("max_step", [None, 1e-3, 2.5e-4, 3e-4])
def test_rk4_equals_the_plants_own_rk4_bit_for_bit(max_step: float | None) -> None:
    # two implementations of the same arithmetic: the plant's unrolled RK4 on float tuples and the
    # integrator's on arrays through a model-exchange right-hand side; identity, so compared exactly
    arm = ArmParameters()
    P, tau = (2.1e5, 1.3e5, 1.7e5, 0.9e5), (0.05, -0.02)
    x0 = (0.85, 1.34, 0.3, -0.2)
    model = _PythonPlant(P, tau, arm)
    integrator = RK4(4, max_step)
    x = np.array(x0)
    expected = x0
    h = 1e-3
    for k in range(50):
        integrator.advance(model, k * h, h, x, restart=False)
        expected = simulate.advance_state(expected, P, tau, h, max_step or h, arm)
        assert tuple(x.tolist()) == expected, k
    n = substep_count(h, max_step)
    assert model.calls == 50 * 4 * n  # four stages per sub-step, nothing more
    assert math.isfinite(x.sum())
