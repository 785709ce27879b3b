"""``SoftArmController``: adaptive position and kernel-based stiffness control as an FMI 2.0 CS slave.

Thin wrapper: the math is :func:`controller.step.controller_step`; this class declares the interface
(the FMU contract), builds :class:`controller.parameters.ControllerParameters` from its parameters, calls one
sample per period ``T`` and packs the outputs. A communication step must be a whole number n >= 1 of
sample periods (to rounding): it runs n samples with the inputs held, and the outputs are those of the
last sample. Outputs are valid right after exitInitializationMode (sample 0 computed
from the initial inputs), so Jacobi hosts hold a meaningful pressure on the first interval.
"""

from __future__ import annotations

import math
import re
from typing import Any

from ..controller.parameters import (
    GEOM_PREDICT_VALUES,
    POSITIVE,
    RANGES,
    Bounds,
    ControllerParameterError,
    ControllerParameters,
    JointGeometry,
    SinusoidReference,
    StiffnessSchedule,
)
from ..controller.references import position_reference
from ..controller.step import (
    INPUT_LIMIT,
    Measurement,
    ReferenceInputs,
    _check_finite,
    controller_step,
    initial_state,
    state_from_vector,
    state_to_vector,
)
from .slave_base import TIME_TOLERANCE, SlaveCallError, SoftArmSlave

MEASUREMENTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
REFERENCE_INPUTS = (
    "q1_ref",
    "q2_ref",
    "q1dot_ref",
    "q2dot_ref",
    "q1ddot_ref",
    "q2ddot_ref",
    "S1_ref",
    "S2_ref",
)
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
PIHAT_OUTPUTS = tuple(f"pihat{j}" for j in range(1, 9))
#: the outputs one sample sets, in the order :meth:`SoftArmController._sample` lists their values
SAMPLE_OUTPUTS = (
    *PRESSURES,
    "q1d",
    "q2d",
    "Sd1",
    "Sd2",
    *PIHAT_OUTPUTS,
    "nu1",
    "nu2",
    "S1hat",
    "S2hat",
    "n_nu_clamped",
    "n_saturated",
)
MAX_SWITCHES = 4  # stiffness-schedule slots per joint
#: the most samples one doStep runs (a bound on its work, as the plant's sub-steps have one)
MAX_SAMPLES_PER_STEP = 100_000

_D = ControllerParameters()
_G = JointGeometry()


def _pair(name: str, values: tuple[float, float], unit: str, text: str) -> list[tuple[str, float, str, str]]:
    return [(f"{name}{i}", values[i - 1], unit, text.format(i=i)) for i in (1, 2)]


# name, default, unit, description
REAL_PARAMETERS: tuple[tuple[str, float, str, str], ...] = (
    *[
        row
        for i in (1, 2)
        for row in (
            (f"R{i}", _G.R, "m", f"pulley radius of joint {i} (known geometry)"),
            (f"lmin{i}", _G.lmin, "m", f"zero-force muscle length of joint {i}"),
            (f"lmax{i}", _G.lmax, "m", f"rest muscle length of joint {i}"),
            (f"q_off{i}", _G.q_off, "rad", f"offset of joint {i}: range [q_off, q_off + (lmax - lmin)/R]"),
        )
    ],
    ("P_max", _D.P_max, "Pa", "highest commanded pressure; the null-space clamp keeps P in [0, P_max]"),
    *_pair("k_hat_S", _D.k_hat_S, "m", "muscle constant K R of joint {i} used by the stiffness estimate"),
    *_pair("Lambda", _D.Lambda, "1/s", "sliding-surface gain lambda of joint {i}"),
    *_pair("K_d", _D.K_d, "N.s/rad", "damping gain of joint {i} in tau_new units (physical: K R K_d)"),
    *_pair("K_s", _D.K_s, "1/s", "stiffness-loop rate of joint {i}: dS/dt = -K_s (S - S_d)"),
    *[
        (
            f"Gamma{j}",
            _D.Gamma[j - 1],
            "1",
            f"adaptation gain of Pi_hat_{j} (pihat{j} unit squared per N.rad)",
        )
        for j in range(1, 9)
    ],
    *[
        (
            f"pihat0_{j}",
            _D.pihat0[j - 1],
            "kg.m" if j in (1, 2, 3, 6, 7) else "N",
            f"initial estimate of Pi_new,{j}",
        )
        for j in range(1, 9)
    ],
    *_pair("S_init", _D.S_init, "N.m/rad", "initial stiffness of joint {i} (sets nu(0))"),
    ("T", _D.T, "s", "sample period; a communication step of n*T (n >= 1) runs n samples, inputs held"),
    *[
        row
        for i, ref in ((1, _D.q_ref1), (2, _D.q_ref2))
        for row in (
            (f"q{i}d_offset", ref.offset, "rad", f"built-in reference q{i}d: mean"),
            (f"q{i}d_amplitude", ref.amplitude, "rad", f"built-in reference q{i}d: amplitude"),
            (f"q{i}d_frequency", ref.frequency, "Hz", f"built-in reference q{i}d: frequency"),
            (f"q{i}d_phase", ref.phase, "rad", f"built-in reference q{i}d: phase at t = 0"),
        )
    ],
    *[
        (
            f"Sd{i}_initial",
            s.initial,
            "N.m/rad",
            f"built-in stiffness reference of joint {i} before its first switch",
        )
        for i, s in ((1, _D.S_ref1), (2, _D.S_ref2))
    ],
    *[
        row
        for i, s in ((1, _D.S_ref1), (2, _D.S_ref2))
        for n in range(1, MAX_SWITCHES + 1)
        for row in (
            (
                f"Sd{i}_t{n}",
                s.switches[n - 1][0] if n <= len(s.switches) else 0.0,
                "s",
                f"time of switch {n} of the stiffness reference of joint {i} (used if n <= Sd{i}_switches)",
            ),
            (
                f"Sd{i}_v{n}",
                s.switches[n - 1][1] if n <= len(s.switches) else 1.0,
                "N.m/rad",
                f"value after switch {n} of the stiffness reference of joint {i}",
            ),
        )
    ],
)
#: which range of controller.parameters.RANGES each Real parameter has: its name's pattern, the class, and
#: the field (None: the pattern's group 1)
_RANGE_OF = (
    (r"(R|lmin|lmax|q_off)[12]", "JointGeometry", None),
    (r"(P_max|T)", "ControllerParameters", None),
    (r"(k_hat_S|Lambda|K_d|K_s|S_init)[12]", "ControllerParameters", None),
    (r"(Gamma)[1-8]", "ControllerParameters", None),
    (r"(pihat0)_[1-8]", "ControllerParameters", None),
    (r"q[12]d_(offset|amplitude|frequency|phase)", "SinusoidReference", None),
    (r"Sd[12]_(initial)", "StiffnessSchedule", None),
    (r"Sd[12]_t[1-9]", "StiffnessSchedule", "t_switch"),
    (r"Sd[12]_v[1-9]", "StiffnessSchedule", "value"),
)


def parameter_bounds(name: str) -> Bounds:
    """The range of the Real parameter ``name`` (``Lambda1``, ``Sd2_v3``) as
    :mod:`controller.parameters` validates it (a switch slot that is not in use is not validated)."""
    for pattern, owner, field in _RANGE_OF:
        match = re.fullmatch(pattern, name)
        if match is not None:
            return RANGES[owner][field or match.group(1)]
    raise KeyError(f"the controller parameter {name} has no range in controller.parameters.RANGES")


#: the range of each measurement and reference input, as the control law checks it (controller.step);
#: a stiffness reference must be > 0 too
INPUT_BOUNDS: dict[str, Bounds] = {
    **{name: (-INPUT_LIMIT, INPUT_LIMIT, True) for name in (*MEASUREMENTS, *REFERENCE_INPUTS)},
    "S1_ref": (POSITIVE[0], INPUT_LIMIT, POSITIVE[2]),
    "S2_ref": (POSITIVE[0], INPUT_LIMIT, POSITIVE[2]),
}
STRING_PARAMETERS = (
    ("stiffness_source", _D.stiffness_source, "stiffness feedback: measured_corrected | estimate | measured"),
    (
        "delay_compensation",
        _D.delay_compensation,
        "none | euler | model: compensate one sample of loop delay (Jacobi hosts such as libcosim, Ecos)",
    ),
    ("reference_source", _D.reference_source, "internal (built-in references) | input (the *_ref inputs)"),
)
# name, default, description, (lowest, highest value)
INTEGER_PARAMETERS = (
    (
        "geom_predict",
        _D.geom_predict,
        "1: actuator geometry at the mid-interval posture q + (T/2) qdot; 0: plain sampled law",
        (min(GEOM_PREDICT_VALUES), max(GEOM_PREDICT_VALUES)),
    ),
    (
        "Sd1_switches",
        len(_D.S_ref1.switches),
        f"number of used stiffness switches of joint 1 (0..{MAX_SWITCHES})",
        (0, MAX_SWITCHES),
    ),
    (
        "Sd2_switches",
        len(_D.S_ref2.switches),
        f"number of used stiffness switches of joint 2 (0..{MAX_SWITCHES})",
        (0, MAX_SWITCHES),
    ),
)
BOOLEAN_PARAMETERS = (
    ("nu_clamp", _D.nu_clamp, "clamp nu so that the pressures stay in [0, P_max] (anti-windup)"),
    ("sd_feedforward", _D.sd_feedforward, "add the rate of S_d in the stiffness law"),
)
REAL_OUTPUTS = (
    *[
        (name, "Pa", f"commanded (applied) pressure of muscle {name[1:]}, held over one sample")
        for name in PRESSURES
    ],
    ("q1d", "rad", "position reference of joint 1 in use"),
    ("q2d", "rad", "position reference of joint 2 in use"),
    ("Sd1", "N.m/rad", "stiffness reference of joint 1 in use"),
    ("Sd2", "N.m/rad", "stiffness reference of joint 2 in use"),
    *[
        (
            f"pihat{j}",
            "kg.m" if j in (1, 2, 3, 6, 7) else "N",
            f"estimate of Pi_new,{j} used for these pressures",
        )
        for j in range(1, 9)
    ],
    ("nu1", "Pa", "null-space coordinate of joint 1 (raises both pressures)"),
    ("nu2", "Pa", "null-space coordinate of joint 2"),
    ("S1hat", "N.m/rad", "stiffness estimate of joint 1"),
    ("S2hat", "N.m/rad", "stiffness estimate of joint 2"),
)
INTEGER_OUTPUTS = (
    (
        "n_nu_clamped",
        "samples in which the null-space clamp limited nu (stiffness outside the feasible band)",
    ),
    ("n_saturated", "samples in which a pressure was clipped (torque infeasible)"),
)
INPUT_DESCRIPTIONS = {
    "q1": ("rad", "measured angle of joint 1"),
    "q2": ("rad", "measured angle of joint 2"),
    "q1dot": ("rad/s", "measured velocity of joint 1"),
    "q2dot": ("rad/s", "measured velocity of joint 2"),
    "S1": ("N.m/rad", "measured stiffness of joint 1 (stiffness_source measured*)"),
    "S2": ("N.m/rad", "measured stiffness of joint 2 (stiffness_source measured*)"),
    "q1_ref": ("rad", "position reference of joint 1 (reference_source = input)"),
    "q2_ref": ("rad", "position reference of joint 2 (reference_source = input)"),
    "q1dot_ref": ("rad/s", "velocity reference of joint 1 (reference_source = input)"),
    "q2dot_ref": ("rad/s", "velocity reference of joint 2 (reference_source = input)"),
    "q1ddot_ref": ("rad/s2", "acceleration reference of joint 1 (reference_source = input)"),
    "q2ddot_ref": ("rad/s2", "acceleration reference of joint 2 (reference_source = input)"),
    "S1_ref": ("N.m/rad", "stiffness reference of joint 1 (reference_source = input)"),
    "S2_ref": ("N.m/rad", "stiffness reference of joint 2 (reference_source = input)"),
}
# start values: the default references at t = 0 (the default scenario starts on the trajectory)
_REF0 = [position_reference(ref, 0.0) for ref in (_D.q_ref1, _D.q_ref2)]
INPUT_STARTS = dict(
    zip(
        ("q1", "q2", "q1dot", "q2dot", "S1", "S2"),
        (_REF0[0][0], _REF0[1][0], _REF0[0][1], _REF0[1][1], *_D.S_init),
        strict=True,
    )
)
REF_STARTS = dict(
    zip(
        REFERENCE_INPUTS,
        (
            _REF0[0][0],
            _REF0[1][0],
            _REF0[0][1],
            _REF0[1][1],
            _REF0[0][2],
            _REF0[1][2],
            _D.S_ref1.initial,
            _D.S_ref2.initial,
        ),
        strict=True,
    )
)
PARAMETER_NAMES = tuple(
    n for n, *_ in REAL_PARAMETERS + STRING_PARAMETERS + INTEGER_PARAMETERS + BOOLEAN_PARAMETERS
)


def parameters_from_values(v: dict[str, Any], t_start: float) -> ControllerParameters:
    """Build validated :class:`ControllerParameters` from FMU parameter values.

    Raises
    ------
    SlaveCallError
        An invalid value, named as the FMU parameter (``Lambda1``, ``lmax2``, ``q1d_offset``) with its
        unit and what is allowed.
    """

    def schedule(i: int) -> StiffnessSchedule:
        n = v[f"Sd{i}_switches"]
        if not 0 <= n <= MAX_SWITCHES:
            raise SlaveCallError(f"Sd{i}_switches = {n} is not allowed: it must be in [0, {MAX_SWITCHES}]")
        switches = tuple((v[f"Sd{i}_t{m}"], v[f"Sd{i}_v{m}"]) for m in range(1, n + 1))
        try:
            return StiffnessSchedule(initial=v[f"Sd{i}_initial"], switches=switches)
        except ControllerParameterError as err:
            raise _in_fmu_terms(err, f"Sd{i}_{{}}") from err

    def joint(i: int) -> JointGeometry:
        try:
            return JointGeometry(R=v[f"R{i}"], lmin=v[f"lmin{i}"], lmax=v[f"lmax{i}"], q_off=v[f"q_off{i}"])
        except ControllerParameterError as err:
            raise _in_fmu_terms(err, f"{{}}{i}") from err

    def sinusoid(i: int) -> SinusoidReference:
        try:
            return SinusoidReference(
                *(v[f"q{i}d_{f}"] for f in ("offset", "amplitude", "frequency", "phase"))
            )
        except ControllerParameterError as err:
            raise _in_fmu_terms(err, f"q{i}d_{{}}") from err

    try:
        return ControllerParameters(
            joint1=joint(1),
            joint2=joint(2),
            P_max=v["P_max"],
            k_hat_S=(v["k_hat_S1"], v["k_hat_S2"]),
            Lambda=(v["Lambda1"], v["Lambda2"]),
            K_d=(v["K_d1"], v["K_d2"]),
            K_s=(v["K_s1"], v["K_s2"]),
            Gamma=tuple(v[f"Gamma{j}"] for j in range(1, 9)),
            pihat0=tuple(v[f"pihat0_{j}"] for j in range(1, 9)),
            S_init=(v["S_init1"], v["S_init2"]),
            T=v["T"],
            t_start=t_start,
            q_ref1=sinusoid(1),
            q_ref2=sinusoid(2),
            S_ref1=schedule(1),
            S_ref2=schedule(2),
            stiffness_source=v["stiffness_source"],
            delay_compensation=v["delay_compensation"],
            geom_predict=v["geom_predict"],
            nu_clamp=v["nu_clamp"],
            sd_feedforward=v["sd_feedforward"],
            reference_source=v["reference_source"],
        )
    except ControllerParameterError as err:
        raise _in_fmu_terms(err, "{}") from err


#: unit of every Real parameter, for messages
_UNITS = {name: unit for name, _, unit, _ in REAL_PARAMETERS}


def _in_fmu_terms(err: ControllerParameterError, pattern: str) -> SlaveCallError:
    """``err`` restated with the FMU's parameter name: ``pattern`` places the package's field name
    (``"{}1"``: ``lmax`` of joint 1 is ``lmax1``); vector entries ``Lambda[0]`` become ``Lambda1``."""
    entry = re.fullmatch(r"(\w+)\[(\d+)\]", err.name)
    switch = re.fullmatch(r"switches\[(\d+)\]\.(t_switch|value)", err.name)
    if switch is not None:  # entry m of a stiffness schedule: Sd<j>_t<m+1> / Sd<j>_v<m+1>
        field = "t" if switch.group(2) == "t_switch" else "v"
        name, value = pattern.format(f"{field}{int(switch.group(1)) + 1}"), err.value
    elif entry is not None:
        base, index = entry.group(1), int(entry.group(2)) + 1
        name = f"pihat0_{index}" if base == "pihat0" else f"{base}{index}"
        value = err.value
    elif err.name in ("q_ref1", "q_ref2"):  # the range check of a whole sinusoid
        j = err.name[-1]
        name = f"q{j}d_offset ± q{j}d_amplitude"
        value = (err.value.offset, err.value.amplitude)
    else:
        name, value = pattern.format(err.name), err.value
    allowed = re.sub(r"\b(lmin|lmax) =", lambda m: pattern.format(m.group(1)) + " =", err.allowed)
    unit = _UNITS.get(name)
    shown = f"{value!r} {unit}" if unit and unit != "1" else repr(value)
    reason = f"it {allowed}" if allowed.startswith("must") else allowed
    return SlaveCallError(f"{name} = {shown} is not allowed: {reason}")


class SoftArmController(SoftArmSlave):
    """Slotine-Li adaptive position control with kernel-based stiffness control (docs/model.md)."""

    author = "softarm"
    description = (
        "Adaptive position and kernel-based stiffness control of an antagonistic McKibben arm "
        "(Trumic, Jovanovic, Fagiolini); joint state in, muscle pressures out"
    )
    #: the pressures and diagnostics are computed from the inputs of the same communication point
    output_dependencies = {  # noqa: RUF012 - read-only class data
        name: (*MEASUREMENTS, *REFERENCE_INPUTS)
        for name in SAMPLE_OUTPUTS
        if name not in PIHAT_OUTPUTS  # the estimates used for P_k come from the state, not the inputs
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # the ranges the parameters' validation enforces (controller.parameters), declared as min/max
        for name, start, unit, text in REAL_PARAMETERS:
            self.parameter(name, start, unit, text, bounds=parameter_bounds(name))
        for name, start, text in STRING_PARAMETERS:
            self.string_parameter(name, start, text)
        for name, start, text, values in INTEGER_PARAMETERS:
            self.integer_parameter(name, start, text, values=values)
        for name, start, text in BOOLEAN_PARAMETERS:
            self.boolean_parameter(name, start, text)
        for name, start in {**INPUT_STARTS, **REF_STARTS}.items():
            self.real_input(name, start, *INPUT_DESCRIPTIONS[name], bounds=INPUT_BOUNDS[name])
        for name, unit, text in REAL_OUTPUTS:
            self.real_output(name, unit, text, discrete=True)
        for name, text in INTEGER_OUTPUTS:
            self.integer_output(name, text)
        self.params: ControllerParameters | None = None
        self.state = None
        self.clamping = False
        self.saturating = False

    def initialize(self) -> None:
        self.params = parameters_from_values(
            dict(zip(PARAMETER_NAMES, self.values(PARAMETER_NAMES), strict=True)), self.start_time
        )
        self.state = initial_state(self.params)
        self.clamping = self.saturating = False
        # preview of sample 0 from the initial inputs: valid outputs before the first doStep
        self._sample(advance=False)

    def initial_outputs(self) -> None:
        self.initialize()

    def check_step(self, current_time: float, step_size: float) -> str | None:
        T = self.params.T
        if step_size <= MAX_SAMPLES_PER_STEP * T:  # the usual case, one comparison (also refuses NaN)
            return None
        return (
            f"step size h = {step_size!r} s needs round(h/T) = {step_size / T:.6g} samples of T = {T!r} s, "
            f"more than the limit {MAX_SAMPLES_PER_STEP} per doStep (h <= {MAX_SAMPLES_PER_STEP * T:g} s)"
        )

    def step(self, current_time: float, step_size: float) -> None:
        # a host's own communication step (fmpy doubles the default one) may span n samples: run them
        # all on the inputs of this communication point, exactly as n steps of T with the inputs held
        T = self.params.T
        n = round(step_size / T)
        if n < 1 or abs(step_size - n * T) > TIME_TOLERANCE * n * T:
            raise SlaveCallError(
                f"step size {step_size!r} s differs from the sample period T = {T!r} s "
                "(a communication step must be a whole number n >= 1 of samples, n*T)"
            )
        measurement = self._first_measurement() if self.step_count == 0 else None
        for _ in range(n):
            self._sample(advance=True, measurement=measurement)

    def _first_measurement(self) -> Measurement | None:
        """The measurement of the first step if the host passed no plant state before it, else None.

        A master that exchanges nothing before the first step (fmpy's ``simulate_ssp`` starts every
        connection at 0.0) hands the controller finite joint angles outside the joints' ranges. Those are
        no state of the arm: sample 0 then uses the inputs' start values, the initial state on the
        reference trajectory that the outputs of initialization were computed from (unless the host set
        other inputs then), and says so. From the second step on such inputs are refused.
        """
        values = self.values(MEASUREMENTS)
        q1, q2 = values[0], values[1]
        g1, g2 = self.params.joint1, self.params.joint2
        if g1.q_lo < q1 < g1.q_hi and g2.q_lo < q2 < g2.q_hi:
            return None
        if not all(math.isfinite(v) and abs(v) <= INPUT_LIMIT for v in values):
            return None  # refused by the sample, naming the input
        start = tuple(INPUT_STARTS[name] for name in MEASUREMENTS)
        self.warn(
            f"no plant state at the first step (q1 = {q1!r} rad, q2 = {q2!r} rad are outside the joints' "
            "ranges: the host passed no plant output before it, as fmpy's simulate_ssp does): sample 0 "
            f"uses the inputs' start values (q1 = {start[0]:.6g} rad, q2 = {start[1]:.6g} rad, "
            f"q1dot = {start[2]:.6g} rad/s, q2dot = {start[3]:.6g} rad/s)"
        )
        return Measurement(*start)

    def _sample(self, *, advance: bool, measurement: Measurement | None = None) -> None:
        if measurement is None:
            measurement = Measurement(*self.values(MEASUREMENTS))
        if self.params.stiffness_source != "estimate":
            # sample 0 uses S_init, not the measured S1, S2: a bad one is refused where it arrives anyway
            _check_finite(("S1", "S2"), measurement[4:6])
        references = (
            ReferenceInputs(*self.values(REFERENCE_INPUTS))
            if self.params.reference_source == "input"
            else None
        )
        pressures, diag, new_state = controller_step(self.state, measurement, references, self.params)
        # every output in one update of the instance dict (the variables are plain attributes)
        self.__dict__.update(
            zip(
                SAMPLE_OUTPUTS,
                (
                    *pressures,
                    *diag.q_d,
                    *diag.S_d,
                    *diag.pihat,
                    *diag.nu,
                    *diag.S_hat,
                    diag.n_nu_clamped,
                    diag.n_saturated,
                ),
                strict=True,
            )
        )
        if not advance:
            return
        self.state = new_state
        if diag.nu_clamped and not self.clamping:
            self.warn(
                "stiffness reference outside the feasible band: nu clamped so that the pressures stay "
                f"in [0, {self.params.P_max:g}] Pa (S_d = {diag.S_d}, S_hat = {diag.S_hat}); "
                "logged once per episode"
            )
        if diag.saturated and not self.saturating:
            self.warn(
                f"torque infeasible: pressures clipped into [0, {self.params.P_max:g}] Pa, "
                "the torque is wrong; logged once per episode"
            )
        self.clamping, self.saturating = diag.nu_clamped, diag.saturated

    def extra_state(self) -> dict[str, Any]:
        return {
            "controller": state_to_vector(self.state) if self.state is not None else None,
            "episodes": [self.clamping, self.saturating],
        }

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self.clamping, self.saturating = (bool(v) for v in state["episodes"])
        if self.initialized:
            self.params = parameters_from_values(
                dict(zip(PARAMETER_NAMES, self.values(PARAMETER_NAMES), strict=True)), self.start_time
            )
            self.state = state_from_vector(state["controller"])
