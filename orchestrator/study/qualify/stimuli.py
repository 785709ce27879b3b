"""The fixed stimuli of the ``reference`` level: inputs over time on the grid ``t_k = start + k h``.

A plant gets muscle pressures (steps, ramps, a sine sweep, inside [0, P_max]) around 3 bar per muscle,
or unbalanced pressures from the first step on (away from equilibrium), and an external torque pulse.
The descriptions give times in seconds: the plant's initial state is not theirs to say (the reference
level starts both plants as the default study does, on the reference trajectory; the figures show it).
A controller gets plant trajectories recorded from our plant under those stimuli, replayed as its
inputs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["PLANT_INPUTS", "Stimulus", "controller_stimuli", "plant_stimuli"]

PLANT_INPUTS = ("P1a", "P1b", "P2a", "P2b", "tau_ext1", "tau_ext2")
CONTROLLER_INPUTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
_MEAN = 3.0e5  # Pa, a muscle's pressure at rest: half of P_max
_STEP = 0.4e5  # Pa, the size of a pressure step or sweep amplitude


@dataclass(frozen=True)
class Stimulus:
    """Input values on a grid (SI units, contract names).

    Attributes
    ----------
    name, description
        Short identifier (used in check ids) and one sentence.
    names
        The input names, the columns of ``table``.
    table
        Shape (N + 1, len(names)): row k holds the inputs over [t_k, t_k+1).
    step, start
        Grid step and start time [s].
    """

    name: str
    description: str
    names: tuple[str, ...]
    table: np.ndarray
    step: float = 1e-3
    start: float = 0.0

    @property
    def stop(self) -> float:
        """Last grid time t_N [s]."""
        return self.start + (len(self.table) - 1) * self.step

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t, table)`` with ``t_k = start + k step``."""
        return self.start + np.arange(len(self.table)) * self.step, self.table


def _plant(
    name: str, description: str, t: np.ndarray, columns: Mapping[str, np.ndarray], h: float
) -> Stimulus:
    table = np.column_stack([columns.get(n, np.zeros_like(t)) for n in PLANT_INPUTS])
    return Stimulus(name, description, PLANT_INPUTS, table, h)


def plant_stimuli(duration: float = 2.0, step: float = 1e-3) -> tuple[Stimulus, ...]:
    """The plant stimuli, each ``duration`` seconds on the grid of ``step`` [s]."""
    n = round(duration / step)
    t = np.arange(n + 1) * step
    rest = np.full_like(t, _MEAN)
    up = np.where(t >= 0.2 * duration, _STEP, 0.0)
    ramp = np.clip((t - 0.1 * duration) / (0.6 * duration), 0.0, 1.0) * _STEP
    f0, f1 = 0.5, 5.0  # Hz, the sweep's start and end frequency
    phase = 2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * duration))
    sweep = _STEP * np.sin(phase)
    pulse = np.where((t >= 0.3 * duration) & (t < 0.3 * duration + 0.05), 1.0, 0.0)
    return (
        _plant(
            "step",
            f"pressure steps at t = {0.2 * duration:g} s: +0.4 bar on P1a, -0.4 bar on P2b, the others "
            "held at 3 bar",
            t,
            {"P1a": rest + up, "P1b": rest, "P2a": rest, "P2b": rest - up},
            step,
        ),
        _plant(
            "ramp",
            f"pressure ramps of +0.4 bar on P1b and P2a from t = {0.1 * duration:g} s to "
            f"{0.7 * duration:g} s, the others held at 3 bar",
            t,
            {"P1a": rest, "P1b": rest + ramp, "P2a": rest + ramp, "P2b": rest},
            step,
        ),
        _plant(
            "sweep",
            f"antagonistic sine sweep of 0.4 bar around 3 bar, {f0:g} Hz to {f1:g} Hz over "
            f"{duration:g} s, on both joints",
            t,
            {"P1a": rest + sweep, "P1b": rest - sweep, "P2a": rest - sweep, "P2b": rest + sweep},
            step,
        ),
        _plant(
            "pulse",
            f"external torque pulse of 0.5 N.m on joint 1 and 0.3 N.m on joint 2 from t = "
            f"{0.3 * duration:g} s for 50 ms, pressures held at 3 bar",
            t,
            {
                "P1a": rest,
                "P1b": rest,
                "P2a": rest,
                "P2b": rest,
                "tau_ext1": 0.5 * pulse,
                "tau_ext2": 0.3 * pulse,
            },
            step,
        ),
        _plant(
            "unbalanced",
            "away from equilibrium: unbalanced pressures from the first step on, held (joint 1 "
            "+-1 bar, joint 2 +-0.5 bar around 3 bar)",
            t,
            {
                "P1a": rest + 2.5 * _STEP,
                "P1b": rest - 2.5 * _STEP,
                "P2a": rest - 1.25 * _STEP,
                "P2b": rest + 1.25 * _STEP,
            },
            step,
        ),
    )


def controller_stimuli(
    recorded: Mapping[str, tuple[np.ndarray, np.ndarray]], step: float
) -> tuple[Stimulus, ...]:
    """Plant trajectories replayed as a controller's inputs.

    Parameters
    ----------
    recorded
        Stimulus name -> ``(columns, table)``: the plant outputs recorded under that stimulus, the
        columns named by contract name (``q1 ... S2``).
    step
        Their grid step [s].
    """
    found = []
    for name, (columns, table) in recorded.items():
        cols = list(columns)
        data = np.column_stack([table[:, cols.index(n)] for n in CONTROLLER_INPUTS])
        found.append(
            Stimulus(
                f"replay-{name}",
                f"our plant's trajectory under the '{name}' stimulus, replayed",
                CONTROLLER_INPUTS,
                data,
                step,
            )
        )
    return tuple(found)
