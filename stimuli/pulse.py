"""A rectangular torque pulse, the external disturbance of the stiffness demo."""

from __future__ import annotations

import math
from dataclasses import dataclass


class PulseParameterError(ValueError):
    """A pulse parameter is out of range; the message names it and the allowed range."""


@dataclass(frozen=True)
class Pulse:
    """``amplitude`` on ``[start, start + duration)``, 0 elsewhere.

    Parameters
    ----------
    start : float
        Onset [s].
    duration : float
        Length [s], >= 0.
    amplitude : float
        Height [N m] (any finite value).
    """

    start: float = 12.0
    duration: float = 0.2
    amplitude: float = 0.0

    def __post_init__(self) -> None:
        for name in ("start", "duration", "amplitude"):
            if not math.isfinite(getattr(self, name)):
                raise PulseParameterError(
                    f"{name} = {getattr(self, name)!r} is not allowed: it must be finite"
                )
        if self.duration < 0.0:
            raise PulseParameterError(f"duration = {self.duration!r} s is not allowed: it must be >= 0")

    def value(self, t: float) -> float:
        """The pulse at time ``t`` [s] (right-continuous at both edges)."""
        return self.amplitude if self.start <= t < self.start + self.duration else 0.0
