"""Fakes for testing the master without FMU binaries.

All fakes use dyadic numbers (h = 0.5, gains of 1/2) where the expected sequences are to be compared
exactly: every intermediate value is then exactly representable in float64, so exact equality is the
right tolerance and any deviation is a logic error, not rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import pytest
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import System, system_from_dict


def integrator(name: str = "plant", x0: float = 1.0) -> FunctionSlave:
    """Moore component: x_{k+1} = x_k + h u_k (explicit Euler); its output does not depend on u directly."""
    state = {"x": x0}

    def step(t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        state["x"] = state["x"] + h * inputs["u"]
        return {"x": state["x"]}

    return FunctionSlave(
        name, outputs={"x": x0}, inputs={"u": 0.0}, step=step, feedthrough=False, units={"x": "m", "u": "m/s"}
    )


def negator(name: str = "controller") -> FunctionSlave:
    """Sampled controller: in doStep(t_k) it computes y_k = -x(t_k) from the input it holds (feedthrough).

    After initialisation its output is already -x(t_0), computed from the initial input.
    """
    return FunctionSlave(
        name,
        outputs={"y": 0.0},
        inputs={"x": 0.0},
        step=lambda t, h, i: {"y": -i["x"]},
        init=lambda i: {"y": -i["x"]},
        units={"x": "m", "y": "m/s"},
    )


def loop_system(
    algorithm: str = "gauss-seidel", stop: float = 4.0, step: float = 0.5, **experiment: Any
) -> System:
    """plant (integrator) and controller (negator) in a feedback loop; plant listed first on purpose."""
    return system_from_dict(
        {
            "experiment": {"stop": stop, "step": step, "algorithm": algorithm, **experiment},
            "components": {"plant": {}, "controller": {}},
            "connections": ["plant.x -> controller.x", "controller.y -> plant.u"],
        }
    )


@pytest.fixture
def make_integrator() -> Callable[..., FunctionSlave]:
    """Factory for :func:`integrator`."""
    return integrator


@pytest.fixture
def make_negator() -> Callable[..., FunctionSlave]:
    """Factory for :func:`negator`."""
    return negator


@pytest.fixture
def make_system() -> Callable[..., System]:
    """Factory for :func:`loop_system`."""
    return loop_system


@pytest.fixture
def loop() -> Callable[..., tuple[System, dict[str, FunctionSlave]]]:
    """Factory: ``loop(algorithm, **experiment) -> (system, fresh slaves)``."""

    def make(algorithm: str = "gauss-seidel", **experiment: Any) -> tuple[System, dict[str, FunctionSlave]]:
        return loop_system(algorithm, **experiment), {"plant": integrator(), "controller": negator()}

    return make
