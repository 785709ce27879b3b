"""``SoftArmPlant``: the 2-DoF arm with antagonistic McKibben muscles as an FMI 2.0 co-simulation slave.

Thin wrapper: the math is in :mod:`plant`; this class declares the interface (the FMU contract), unpacks the
variables, calls :func:`plant.simulate.advance` and packs the outputs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..plant.actuator import JointRangeError, check_joint_range, clip_pressure, pair_stiffness, pair_torque
from ..plant.equilibrium import HOLD_STIFFNESS, holding_pressures
from ..plant.parameters import ARM_RANGES, MUSCLE_RANGES, NON_NEGATIVE, ArmParameters, MuscleParameters
from ..plant.simulate import (
    H_MAX_RANGE,
    MAX_SUBSTEPS,
    WorkLimitError,
    advance_state,
    check_h_max,
    check_substeps,
)
from .slave_base import SlaveCallError, SoftArmSlave

PRESSURES = ("P1a", "P1b", "P2a", "P2b")
EXTERNAL_TORQUES = ("tau_ext1", "tau_ext2")
STATE = ("q1", "q2", "q1dot", "q2dot")
INITIAL_STATE = ("q1_0", "q2_0", "q1dot_0", "q2dot_0")

_ARM = ArmParameters()
_MUSCLE = MuscleParameters()
# name, default, unit, description
ARM_PARAMETERS = (
    ("m1", _ARM.m1, "kg", "mass of link 1"),
    ("m2", _ARM.m2, "kg", "mass of link 2"),
    ("l1", _ARM.l1, "m", "length of link 1 (centre of mass at l1/2)"),
    ("l2", _ARM.l2, "m", "length of link 2 (centre of mass at l2/2)"),
    ("I1", _ARM.I1, "kg.m2", "moment of inertia of link 1 about its centre of mass"),
    ("I2", _ARM.I2, "kg.m2", "moment of inertia of link 2 about its centre of mass"),
    ("g", _ARM.g, "m/s2", "gravity acceleration along -y (q1 = 0 is the horizontal arm)"),
    ("P_max", _ARM.P_max, "Pa", "highest muscle gauge pressure (relief valve); inputs above are clipped"),
)
MUSCLE_PARAMETERS = (
    ("K", _MUSCLE.K, "1", "Chou-Hannaford constant 3/(4 pi n^2) of joint {i}'s muscles"),
    ("lmax", _MUSCLE.lmax, "m", "rest (maximum) muscle length of joint {i}"),
    ("lmin", _MUSCLE.lmin, "m", "zero-force (fully contracted) muscle length of joint {i}"),
    ("R", _MUSCLE.R, "m", "pulley radius of joint {i}"),
    ("q_off", _MUSCLE.q_off, "rad", "joint {i} offset: range [q_off, q_off + (lmax - lmin)/R]"),
)
# The arm starts at rest at the first posture of the study's references, q_d(0) with
# q_d,1 = 0.85 + 0.40 sin(pi t), q_d,2 = 0.95 + 0.45 sin(1.4 pi t + pi/3), evaluated exactly as the
# controller evaluates its references (same float operations), i.e. (0.85, 1.339711) rad. The study's
# scenarios start on the trajectory: they set q1dot_0, q2dot_0 to qdot_d(0) (1.256637, 0.989602) rad/s.
INITIAL_VALUES = (
    0.85 + 0.40 * math.sin(0.0),
    0.95 + 0.45 * math.sin(math.pi / 3.0),
    0.0,
    0.0,
)
#: the pressure inputs' start values: those that hold the default arm at rest at the default posture
#: (gravity torque, stiffness HOLD_STIFFNESS), to the 16 significant digits pythonfmu writes into the
#: model description (so that a host that sets the written start values sets exactly these); the FMU
#: recomputes them from its parameters at initialisation (SoftArmPlant._held_pressures)
HELD_PRESSURES = tuple(float(f"{v:.16g}") for v in holding_pressures(INITIAL_VALUES[:2], _ARM))
OUTPUTS = (
    ("q1", "rad", "angle of joint 1 from the horizontal +x axis"),
    ("q2", "rad", "angle of joint 2 relative to link 1"),
    ("q1dot", "rad/s", "velocity of joint 1"),
    ("q2dot", "rad/s", "velocity of joint 2"),
    ("S1", "N.m/rad", "true stiffness of joint 1 at the current posture with the pressures applied"),
    ("S2", "N.m/rad", "true stiffness of joint 2 at the current posture with the pressures applied"),
    ("tau1", "N.m", "elastic muscle torque at joint 1"),
    ("tau2", "N.m", "elastic muscle torque at joint 2"),
)

PARAMETER_NAMES = tuple(n for n, *_ in ARM_PARAMETERS) + tuple(
    f"{n}{i}" for i in (1, 2) for n, *_ in MUSCLE_PARAMETERS
)


def arm_from_values(values: Mapping[str, float]) -> ArmParameters:
    """Build the validated :class:`ArmParameters` from FMU parameter values (raises on non-physical ones)."""
    muscles = [
        MuscleParameters(**{name: values[f"{name}{i}"] for name, *_ in MUSCLE_PARAMETERS}) for i in (1, 2)
    ]
    return ArmParameters(
        **{name: values[name] for name, *_ in ARM_PARAMETERS}, joint1=muscles[0], joint2=muscles[1]
    )


def check_initial_angles(angles: tuple[float, float], arm: ArmParameters) -> None:
    """Refuse initial joint angles ``q1_0, q2_0`` [rad] outside the joint ranges of ``arm``.

    Raises
    ------
    SlaveCallError
        Naming the angle, its value and the range.
    """
    try:
        check_joint_range(angles, arm)
    except JointRangeError as err:
        raise SlaveCallError(
            f"initial state q{err.joint}_0 = {err.angle!r} rad is not allowed: it must lie in the "
            f"joint's range [{err.q_lo:.6g}, {err.q_hi:.6g}] rad (muscle lengths in [lmin, lmax])"
        ) from err


def check_parameters(values: Mapping[str, float]) -> ArmParameters:
    """Check FMU parameter values as exitInitializationMode does, before any FMU is loaded.

    Parameters
    ----------
    values
        Every parameter by its FMU name (:data:`PARAMETER_NAMES`, :data:`INITIAL_STATE`, ``h_max``),
        finite.

    Returns
    -------
    ArmParameters
        The validated arm.

    Raises
    ------
    ValueError
        The first value the FMU would refuse (a :class:`~plant.parameters.PlantParameterError`, a
        :class:`~plant.simulate.WorkLimitError` or a :class:`SlaveCallError`), naming it and its range.
    """
    arm = arm_from_values(values)
    check_h_max(values["h_max"])
    check_initial_angles((values["q1_0"], values["q2_0"]), arm)
    return arm


class SoftArmPlant(SoftArmSlave):
    """2-DoF planar arm, each joint driven by an antagonistic McKibben pair (docs/model.md)."""

    author = "softarm"
    description = (
        "2-DoF planar arm with antagonistic McKibben muscles (Chou-Hannaford); "
        "pressures in, joint state and stiffness out"
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # the ranges the parameters' validation enforces (plant.parameters), declared as min/max
        for name, start, unit, text in ARM_PARAMETERS:
            self.parameter(name, start, unit, text, bounds=ARM_RANGES[name])
        for i in (1, 2):
            for name, start, unit, text in MUSCLE_PARAMETERS:
                self.parameter(f"{name}{i}", start, unit, text.format(i=i), bounds=MUSCLE_RANGES[name])
        for name, start, (unit, text) in zip(
            INITIAL_STATE,
            INITIAL_VALUES,
            (
                ("rad", "initial q1"),
                ("rad", "initial q2"),
                ("rad/s", "initial q1dot"),
                ("rad/s", "initial q2dot"),
            ),
            strict=True,
        ):
            self.parameter(name, start, unit, text)
        self.parameter(
            "h_max",
            1e-3,
            "s",
            f"longest RK4 sub-step, in [{H_MAX_RANGE[0]:g}, {H_MAX_RANGE[1]:g}] s; each communication "
            f"step uses ceil(step/h_max) equal sub-steps, at most {MAX_SUBSTEPS}",
            bounds=(*H_MAX_RANGE, True),
        )
        s1, s2 = HOLD_STIFFNESS
        for name, start in zip(PRESSURES, HELD_PRESSURES, strict=True):
            self.real_input(
                name,
                start,
                "Pa",
                f"gauge pressure of muscle {name[1:]}, clipped into [0, P_max]; start: the pressure that "
                f"holds the arm at rest at q1_0, q2_0 with stiffness S1 = {s1:g}, S2 = {s2:g} N.m/rad "
                "(recomputed from the parameters at initialisation if all four still hold their start)",
                bounds=NON_NEGATIVE,  # a gauge pressure: a value below 0 is applied as 0
            )
        for i, name in enumerate(EXTERNAL_TORQUES, start=1):
            self.real_input(name, 0.0, "N.m", f"external torque at joint {i}")
        for name, unit, text in OUTPUTS:
            self.real_output(name, unit, text)
        self.arm: ArmParameters | None = None
        self.applied = (0.0, 0.0, 0.0, 0.0)
        self.clipping = [False] * 4

    def initialize(self) -> None:
        self.arm = arm_from_values(dict(zip(PARAMETER_NAMES, self.values(PARAMETER_NAMES), strict=True)))
        check_h_max(self.h_max)
        state = self.finite_inputs(INITIAL_STATE)
        check_initial_angles(state[:2], self.arm)
        self.clipping = [False] * 4
        held = self._held_pressures(state[:2])
        if held is not None:  # the host set no pressures: hold the posture the parameters give
            self.__dict__.update(zip(PRESSURES, held, strict=True))
        self.applied = self._applied_pressures()
        self._publish(state)

    def initial_outputs(self) -> None:
        self.arm = arm_from_values(dict(zip(PARAMETER_NAMES, self.values(PARAMETER_NAMES), strict=True)))
        p_max = self.arm.P_max
        state = self.finite_inputs(INITIAL_STATE)
        held = None
        try:
            check_joint_range(state[:2], self.arm)
            held = self._held_pressures(state[:2], quiet=True)
        except JointRangeError:
            pass  # refused at exitInitializationMode; the preview shows the inputs as they are
        given = self.finite_inputs(PRESSURES) if held is None else held
        self.applied = tuple(clip_pressure(v, p_max) for v in given)
        self._publish(state)

    def _held_pressures(
        self, angles: tuple[float, float], *, quiet: bool = False
    ) -> tuple[float, float, float, float] | None:
        """The holding pressures at ``angles`` if all four pressure inputs still hold their start values
        (a host that sets them, even to other values for one muscle, is obeyed), else None."""
        if tuple(getattr(self, name) for name in PRESSURES) != HELD_PRESSURES:
            return None
        held = tuple(float(v) for v in holding_pressures(angles, self.arm))
        p_max = self.arm.P_max
        outside = [f"{n} = {v:.6g} Pa" for n, v in zip(PRESSURES, held, strict=True) if not 0.0 <= v <= p_max]
        if outside and not quiet:
            self.warn(
                f"the posture q1_0, q2_0 = {angles} rad cannot be held with stiffness {HOLD_STIFFNESS} "
                f"N.m/rad: {', '.join(outside)} outside [0, {p_max:g}] Pa; applied clipped (set the "
                "pressure inputs to choose others)"
            )
        return held

    def check_step(self, current_time: float, step_size: float) -> str | None:
        if step_size <= MAX_SUBSTEPS * self.h_max:  # the usual case, one comparison
            return None
        try:
            check_substeps(step_size, self.h_max)
        except WorkLimitError as err:
            return str(err)
        return None

    def step(self, current_time: float, step_size: float) -> None:
        self.applied = self._applied_pressures()
        tau_ext = self.finite_inputs(EXTERNAL_TORQUES)
        x0 = (self.q1, self.q2, self.q1dot, self.q2dot)
        try:
            x = advance_state(x0, self.applied, tau_ext, step_size, self.h_max, self.arm)
        except (ArithmeticError, ValueError) as err:  # overflow, or a domain error of a non-finite state
            raise SlaveCallError(
                f"the arm cannot be integrated over [{current_time:.9g}, {current_time + step_size:.9g}] s "
                f"({err}): state (q1, q2, q1dot, q2dot) = {x0} rad, rad/s, inputs tau_ext1, tau_ext2 = "
                f"{tau_ext} N.m, pressures {self.applied} Pa; the torques must keep the state finite"
            ) from err
        m1, m2 = self.arm.muscles
        # the usual case in two comparisons each (a NaN angle fails them too); the message from the check
        if not (m1.q_lo <= x[0] <= m1.q_hi and m2.q_lo <= x[1] <= m2.q_hi):
            try:
                check_joint_range(x[:2], self.arm)
            except ValueError as err:
                raise SlaveCallError(f"at t = {current_time + step_size:.9g} s {err}") from err
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])):
            raise SlaveCallError(f"the state became non-finite at t = {current_time + step_size:.9g} s: {x}")
        self._publish(x)

    def _applied_pressures(self) -> tuple[float, float, float, float]:
        raw = self.finite_inputs(PRESSURES)
        p_max = self.arm.P_max
        a, b, c, d = raw
        if (
            0.0 <= a <= p_max and 0.0 <= b <= p_max and 0.0 <= c <= p_max and 0.0 <= d <= p_max
        ) and True not in self.clipping:
            return raw  # the usual case: in range, and no clipping episode to end
        applied = tuple(clip_pressure(v, p_max) for v in raw)
        for j, name in enumerate(PRESSURES):
            clipped = applied[j] != raw[j]
            if clipped and not self.clipping[j]:
                self.warn(
                    f"input {name} = {raw[j]!r} Pa is outside [0, {p_max:g}] Pa; "
                    "applied clipped (logged once until it is back in range)"
                )
            self.clipping[j] = clipped
        return applied

    def _publish(self, x: tuple[float, float, float, float]) -> None:
        self.q1, self.q2, self.q1dot, self.q2dot = x
        # outputs at t_k use the pressures held over the interval that ended at t_k (no feedthrough)
        (pa1, pb1, pa2, pb2), (m1, m2) = self.applied, self.arm.muscles
        self.S1, self.S2 = pair_stiffness(x[0], pa1, pb1, m1), pair_stiffness(x[1], pa2, pb2, m2)
        self.tau1, self.tau2 = pair_torque(x[0], pa1, pb1, m1), pair_torque(x[1], pa2, pb2, m2)

    def extra_state(self) -> dict[str, Any]:
        return {"applied": [float(v) for v in self.applied], "clipping": list(self.clipping)}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self.applied = tuple(float(v) for v in state["applied"])
        self.clipping = [bool(v) for v in state["clipping"]]
        if self.initialized:
            self.arm = arm_from_values(dict(zip(PARAMETER_NAMES, self.values(PARAMETER_NAMES), strict=True)))
