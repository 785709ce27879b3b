"""Physical parameters of the arm and its antagonistic McKibben muscles (docs/model.md: the default arm and
muscle parameters)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np


class PlantParameterError(ValueError):
    """A plant parameter has a non-physical value; the message names it, its value and the allowed range."""


#: The values a parameter may take, as ``(low, high, low_included)``: finite, above ``low`` (or equal to
#: it when ``low_included``) and at most ``high``.
Bounds = tuple[float, float, bool]
POSITIVE: Bounds = (0.0, math.inf, False)
NON_NEGATIVE: Bounds = (0.0, math.inf, True)
FINITE: Bounds = (-math.inf, math.inf, True)
#: the range of each of the arm's scalar parameters, as :meth:`ArmParameters.validate` enforces it (the
#: plant FMU declares the same ranges as min/max: fmus/plant_fmu.py)
ARM_RANGES: dict[str, Bounds] = {
    "m1": POSITIVE,
    "m2": POSITIVE,
    "l1": POSITIVE,
    "l2": POSITIVE,
    "I1": POSITIVE,
    "I2": POSITIVE,
    "P_max": POSITIVE,
    "g": NON_NEGATIVE,  # 0: a horizontal plane
}
#: the range of each parameter of a muscle pair (:meth:`MuscleParameters.validate`; lmin < lmax too)
MUSCLE_RANGES: dict[str, Bounds] = {
    "K": POSITIVE,
    "lmax": POSITIVE,
    "lmin": POSITIVE,
    "R": POSITIVE,
    "q_off": FINITE,
}


def allowed(bounds: Bounds) -> str:
    """What ``bounds`` allows, as a message says it: ``"finite and > 0"``."""
    low, high, included = bounds
    parts = ["finite"]
    if low > -math.inf:
        parts.append(f"{'>=' if included else '>'} {low:g}")
    if high < math.inf:
        parts.append(f"<= {high:g}")
    return " and ".join(parts)


def _require(name: str, value: float, bounds: Bounds) -> None:
    low, high, included = bounds
    if not (math.isfinite(value) and (value >= low if included else value > low) and value <= high):
        raise PlantParameterError(f"{name} = {value!r} is not allowed: it must be {allowed(bounds)}")


@dataclass(frozen=True)
class MuscleParameters:
    """One antagonistic muscle pair on a pulley (Chou–Hannaford model; docs/model.md).

    Parameters
    ----------
    K : float
        Dimensionless Chou–Hannaford constant, ``3/(4 pi n^2)`` [-].
    lmax : float
        Rest (uninflated, maximum) muscle length [m].
    lmin : float
        Zero-force (fully contracted) muscle length [m].
    R : float
        Pulley radius [m].
    q_off : float
        Joint offset: the joint range is ``[q_off, q_off + (lmax - lmin)/R]`` [rad].
    """

    K: float = 0.04
    lmax: float = 0.300
    lmin: float = 0.225
    R: float = 0.04
    q_off: float = 0.0

    def validate(self, joint: str = "") -> None:
        """Raise :class:`PlantParameterError` for a non-physical value.

        ``joint`` is appended to the names in the message (``"1"``: ``lmin1``, as the FMU calls it).
        """
        for name, bounds in MUSCLE_RANGES.items():
            _require(name + joint, getattr(self, name), bounds)
        if self.lmin >= self.lmax:
            raise PlantParameterError(
                f"lmin{joint} = {self.lmin!r} m is not allowed: it must be < lmax{joint} = {self.lmax!r} m"
            )

    @property
    def k(self) -> float:
        """Torque constant ``K R`` [m]."""
        return self.K * self.R

    @property
    def q_lo(self) -> float:
        """Lower end of the admissible joint range, where muscle b is at ``lmin`` [rad]."""
        return self.q_off

    @property
    def q_hi(self) -> float:
        """Upper end of the admissible joint range, where muscle a is at ``lmin`` [rad]."""
        return self.q_off + (self.lmax - self.lmin) / self.R


@dataclass(frozen=True)
class ArmParameters:
    """Rigid 2-DoF planar arm (docs/model.md: the arm model) with one muscle pair per joint.

    Parameters
    ----------
    m1, m2 : float
        Link masses [kg].
    l1, l2 : float
        Link lengths [m]; each centre of mass is at mid-link.
    I1, I2 : float
        Link moments of inertia about their own centre of mass [kg m^2].
    g : float
        Gravity acceleration along -y [m/s^2]; 0 is allowed (horizontal plane).
    joint1, joint2 : MuscleParameters
        Muscle pairs of joints 1 and 2.
    P_max : float
        Highest gauge pressure a muscle accepts (relief valve) [Pa].
    """

    m1: float = 1.2
    m2: float = 0.8
    l1: float = 0.30
    l2: float = 0.25
    I1: float = 1.2 * 0.30**2 / 12.0
    I2: float = 0.8 * 0.25**2 / 12.0
    g: float = 9.81
    joint1: MuscleParameters = field(default_factory=MuscleParameters)
    joint2: MuscleParameters = field(default_factory=MuscleParameters)
    P_max: float = 6.0e5

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`PlantParameterError` naming the first non-physical parameter."""
        for name, bounds in ARM_RANGES.items():
            _require(name, getattr(self, name), bounds)
        self.joint1.validate("1")
        self.joint2.validate("2")

    @property
    def muscles(self) -> tuple[MuscleParameters, MuscleParameters]:
        """The muscle pairs of joints 1 and 2."""
        return (self.joint1, self.joint2)

    @cached_property
    def base_tuple(self) -> tuple[float, float, float, float, float]:
        """Base parameters ``a1..a5`` as plain floats, computed once (hot path of the integrator)."""
        lc1, lc2 = self.l1 / 2.0, self.l2 / 2.0
        return (
            self.I1 + self.m1 * lc1**2 + self.I2 + self.m2 * (self.l1**2 + lc2**2),
            self.I2 + self.m2 * lc2**2,
            self.m2 * self.l1 * lc2,
            (self.m1 * lc1 + self.m2 * self.l1) * self.g,
            self.m2 * lc2 * self.g,
        )

    def base_parameters(self) -> np.ndarray:
        """Base parameters ``a1..a5`` of the linear parameterisation (docs/model.md: the base parameters).

        Returns
        -------
        numpy.ndarray
            ``[a1, a2, a3]`` in kg m^2 followed by ``[a4, a5]`` in N m.
        """
        return np.array(self.base_tuple)


def scalar_field_names() -> tuple[str, ...]:
    """Names of the arm's own scalar fields (not the muscle pairs), in declaration order."""
    return tuple(f.name for f in fields(ArmParameters) if f.name not in ("joint1", "joint2"))
