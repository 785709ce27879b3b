"""``TorquePulse``: a rectangular external-torque pulse per joint, as an FMI 2.0 co-simulation slave.

Wire ``pulse.tau1 -> plant.tau_ext1`` (and 2) to show what joint stiffness does against a disturbance.
The output at communication point t_k is the pulse value on ``[t_k, t_k+1)``.
"""

from __future__ import annotations

from typing import Any

from ..stimuli.pulse import RANGES, Pulse
from .slave_base import SoftArmSlave


class TorquePulse(SoftArmSlave):
    """Rectangular torque pulses ``amplitude_i`` of length ``duration`` from ``start``, every ``period``."""

    author = "softarm"
    description = "Rectangular external-torque pulse for each joint (disturbance source)"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # the ranges stimuli.pulse enforces, declared as min/max
        self.parameter("start", Pulse.start, "s", "onset of the pulse", bounds=RANGES["start"])
        self.parameter(
            "duration", Pulse.duration, "s", "length of each pulse (>= 0)", bounds=RANGES["duration"]
        )
        period = "repetition period; 0 for a single pulse, else > duration"
        self.parameter("period", Pulse.period, "s", period, bounds=RANGES["period"])
        for i in (1, 2):
            self.parameter(
                f"amplitude{i}",
                0.0,
                "N.m",
                f"torque at joint {i} during the pulse",
                bounds=RANGES["amplitude"],
            )
            self.real_output(f"tau{i}", "N.m", f"external torque for joint {i}", discrete=True)
        self.pulses: tuple[Pulse, Pulse] | None = None

    def initialize(self) -> None:
        self.pulses = tuple(
            Pulse(self.start, self.duration, getattr(self, f"amplitude{i}"), self.period) for i in (1, 2)
        )
        self._publish(self.start_time)

    def step(self, current_time: float, step_size: float) -> None:
        self._publish(current_time + step_size)

    def _publish(self, t: float) -> None:
        self.tau1, self.tau2 = (p.value(t) for p in self.pulses)

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        if self.initialized:
            self.pulses = tuple(
                Pulse(self.start, self.duration, getattr(self, f"amplitude{i}"), self.period) for i in (1, 2)
            )
