"""A rectangular torque pulse, the external disturbance of the stiffness demo."""

from __future__ import annotations

import math
from dataclasses import dataclass


class PulseParameterError(ValueError):
    """A pulse parameter is out of range; the message names it and the allowed range."""


#: the range of each parameter as ``(low, high, low_included)`` (finite, ``low <= x <= high``), as
#: :class:`Pulse` enforces it; the pulse FMU declares them as min/max. ``period`` is 0 or > duration.
RANGES: dict[str, tuple[float, float, bool]] = {
    "start": (-math.inf, math.inf, True),
    "duration": (0.0, math.inf, True),
    "amplitude": (-math.inf, math.inf, True),
    "period": (0.0, math.inf, True),  # 0, or > duration (>= 0)
}


@dataclass(frozen=True)
class Pulse:
    """``amplitude`` on ``[start + n period, start + n period + duration)``, 0 elsewhere.

    Parameters
    ----------
    start : float
        Onset of the first pulse [s].
    duration : float
        Length of each pulse [s], >= 0.
    amplitude : float
        Height [N m] (any finite value).
    period : float
        Repetition period [s]; 0 for a single pulse, else > ``duration``.
    """

    start: float = 4.0
    duration: float = 0.05
    amplitude: float = 0.0
    period: float = 0.0

    def __post_init__(self) -> None:
        for name in RANGES:
            if not math.isfinite(getattr(self, name)):
                raise PulseParameterError(
                    f"{name} = {getattr(self, name)!r} is not allowed: it must be finite"
                )
        if self.duration < RANGES["duration"][0]:
            raise PulseParameterError(f"duration = {self.duration!r} s is not allowed: it must be >= 0")
        if self.period != 0.0 and not self.period > self.duration:
            raise PulseParameterError(
                f"period = {self.period!r} s is not allowed: it must be 0 (one pulse) or > duration"
            )

    def value(self, t: float) -> float:
        """The pulse at time ``t`` [s] (right-continuous at both edges)."""
        if t < self.start:
            return 0.0
        since = t - self.start
        if self.period > 0.0:
            since -= self.period * math.floor(since / self.period)
        return self.amplitude if since < self.duration else 0.0
