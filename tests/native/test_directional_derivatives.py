"""The native plant's ``fmi2GetDirectionalDerivative``: exact derivatives (forward mode, in C) against
central differences of the independent Python model (``plant/``), the value parts bit for bit, and the
refusals.

The Python side is the model of ``plant/`` called directly (``plant.actuator``, ``plant.equilibrium``,
``plant.simulate``), evaluated as the FMU defines its unknowns: in initialization mode the initial
unknowns as functions of the parameters, the start values and the inputs (the holding pressures while
the pressure inputs hold their start values), after it the outputs and the state derivatives at the
current states and inputs with the pressures clipped into ``[0, P_max]``.
"""

from __future__ import annotations

import ctypes
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Real, fmi2ValueReference
from softarm.plant.actuator import clip_pressure, muscle_lengths, pair_stiffness, pair_torque
from softarm.plant.equilibrium import holding_pressures
from softarm.plant.parameters import ArmParameters, MuscleParameters
from softarm.plant.simulate import state_derivative

STATES = ("q1", "q2", "q1dot", "q2dot")
INITIAL = ("q1_0", "q2_0", "q1dot_0", "q2dot_0")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
TORQUES = ("tau_ext1", "tau_ext2")
OUTPUTS = (*STATES, "S1", "S2", "tau1", "tau2")
ARM = ("m1", "m2", "l1", "l2", "I1", "I2", "g", "P_max")
MUSCLE = ("K", "lmax", "lmin", "R", "q_off")
DERIVATIVES = tuple(f"der({n})" for n in STATES)
UNKNOWNS = (*OUTPUTS, *DERIVATIVES)
#: value references of the state derivatives: SA_NVARS + i (model.h, SA_VR_DERIVATIVE)
N_VARIABLES = 37
FMI_ERROR = 3

#: the seeded random points of the comparison with central differences (each gives one initialization
#: mode Jacobian and one after initialization)
POINTS = 200
#: central-difference step relative to a known's typical size. The differences with this step and half
#: of it are combined by Richardson extrapolation, (4 D(h/2) - D(h)) / 3, which cancels the step^2 term
#: of the truncation error: what remains is about step^4 = 1e-16 (truncation) and eps / step = 2e-12
#: (rounding) of the row's scale. A plain central difference would need step ~ eps^(1/3) and be good to
#: only ~1e-9 (measured: its error falls as step^2 from 5.8e-7 at 1e-4 to 5.8e-9 at 1e-5)
RELATIVE_STEP = 1e-4
#: the largest scaled difference allowed between the FMU's derivative and the extrapolated central
#: difference: these are good to about 1e-11 (above), so 1e-6 only fails on a wrong derivative
TOLERANCE = 1e-6


# ---------------------------------------------------------------------------------------------- the model
def arm_of(values: dict[str, float]) -> ArmParameters:
    """The arm of the FMU's parameter values (as ``fmus/plant_fmu.arm_from_values``)."""
    muscles = [MuscleParameters(**{n: values[f"{n}{i}"] for n in MUSCLE}) for i in (1, 2)]
    return ArmParameters(**{n: values[n] for n in ARM}, joint1=muscles[0], joint2=muscles[1])


def in_range(q: tuple[float, ...], arm: ArmParameters) -> bool:
    return all(m.q_lo <= q[i] <= m.q_hi for i, m in enumerate(arm.muscles))


def applied_pressures(values: dict[str, float], initializing: bool, start: tuple[float, ...]) -> list[float]:
    """The pressures the FMU applies: the holding pressures at (q1_0, q2_0) in initialization mode while
    the four pressure inputs hold their start values (inside the joint range), else the inputs; clipped."""
    arm = arm_of(values)
    given = tuple(values[n] for n in PRESSURES)
    q0 = (values["q1_0"], values["q2_0"])
    if initializing and given == start and in_range(q0, arm):
        given = tuple(float(v) for v in holding_pressures(q0, arm))
    return [clip_pressure(v, arm.P_max) for v in given]


def unknowns(
    values: dict[str, float],
    initializing: bool,
    start: tuple[float, ...],
    held: tuple[float, ...] | None = None,
) -> np.ndarray:
    """The twelve unknowns (outputs, then state derivatives) of the Python model at ``values``; after
    initialization S and tau hold the pressures ``held`` (those applied at initialization: constants, as
    the outputs keep the pressures applied over the last step)."""
    arm = arm_of(values)
    x = tuple(values[n] for n in (INITIAL if initializing else STATES))
    P = applied_pressures(values, initializing, start)
    tau_ext = tuple(values[n] for n in TORQUES)
    H = P if held is None else held
    S = [pair_stiffness(x[i], H[2 * i], H[2 * i + 1], m) for i, m in enumerate(arm.muscles)]
    tau = [pair_torque(x[i], H[2 * i], H[2 * i + 1], m) for i, m in enumerate(arm.muscles)]
    return np.array([*x, *S, *tau, *state_derivative(x, P, tau_ext, arm)])


def typical_size(name: str, value: float) -> float:
    """The size of a typical change of a known, in its unit: 1 rad, 1 rad/s, 1 N.m, 1e5 Pa (a bar), and
    for the other parameters their value (all positive)."""
    if name in STATES or name in INITIAL or name.startswith("q_off") or name in TORQUES:
        return 1.0
    if name in PRESSURES:
        return 1e5
    return abs(value)


def central_differences(values, knowns, initializing, start, held=None) -> np.ndarray:
    """12 x len(knowns) Jacobian of :func:`unknowns` by central differences with Richardson extrapolation
    (steps: RELATIVE_STEP and half of it times the known's typical size; each difference is divided by
    the step actually represented)."""

    def difference(name: str, h: float) -> np.ndarray:
        up, down = dict(values), dict(values)
        up[name], down[name] = values[name] + h, values[name] - h
        return (unknowns(up, initializing, start, held) - unknowns(down, initializing, start, held)) / (
            up[name] - down[name]
        )

    columns = []
    for name in knowns:
        h = RELATIVE_STEP * typical_size(name, values[name])
        columns.append((4.0 * difference(name, 0.5 * h) - difference(name, h)) / 3.0)
    return np.array(columns).T


def fmu_jacobian(fmu, knowns) -> np.ndarray:
    """12 x len(knowns) Jacobian from the FMU: one call per known seeded with 1."""
    vrs = unknown_vrs(fmu)
    return np.array([fmu.slave.getDirectionalDerivative(vrs, [fmu.vr[k]], [1.0]) for k in knowns]).T


def unknown_vrs(fmu) -> list[int]:
    return [fmu.vr[n] for n in OUTPUTS] + [N_VARIABLES + i for i in range(len(STATES))]


def row_scales(J_fd: np.ndarray, sizes: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each unknown's scale: the largest change of it that a typical change of any known makes, or its
    own size if larger (never 0: 1e-300 at least)."""
    return np.maximum(np.maximum(np.max(np.abs(J_fd) * sizes, axis=1), np.abs(y)), 1e-300)


def scaled_errors(J: np.ndarray, J_fd: np.ndarray, sizes: np.ndarray, y: np.ndarray) -> np.ndarray:
    """|J - J_fd| times the known's typical size, relative to the row's scale (:func:`row_scales`). An
    entry that is (near) zero is so compared with what the unknown does otherwise: central differences
    resolve an entry only to a fraction of that scale (their rounding error is eps |y| / step), never to
    its own size."""
    return np.abs(J - J_fd) * sizes / row_scales(J_fd, sizes, y)[:, None]


# ---------------------------------------------------------------------------------------------- points
def draw_parameters(rng: np.random.Generator, defaults: dict[str, float], k: int) -> dict[str, float]:
    """The defaults (first points), or each arm and muscle parameter drawn around its default."""
    values = dict(defaults)
    if k < 10:
        return values
    for name in ("m1", "m2", "l1", "l2", "I1", "I2", "K1", "K2", "R1", "R2", "lmax1", "lmax2"):
        values[name] = defaults[name] * rng.uniform(0.8, 1.2)
    for i in (1, 2):
        values[f"lmin{i}"] = values[f"lmax{i}"] * rng.uniform(0.65, 0.85)
        values[f"q_off{i}"] = rng.uniform(-0.5, 0.5)
    values["g"] = defaults["g"] * rng.uniform(0.5, 1.2)
    values["P_max"] = defaults["P_max"] * rng.uniform(0.8, 1.3)
    return values


def draw_pressure(rng: np.random.Generator, p_max: float) -> float:
    """Mostly inside [0, P_max], some below 0 or above P_max; never within 1 % of P_max of either end
    (the kinks of the clipping, where no difference quotient converges)."""
    u = rng.random()
    if u < 0.1:
        return -p_max * rng.uniform(0.01, 0.2)
    if u < 0.2:
        return p_max * rng.uniform(1.01, 1.2)
    return p_max * rng.uniform(0.01, 0.99)


def draw_state(rng: np.random.Generator, arm: ArmParameters) -> list[float]:
    """Angles inside each joint's range (5 % away from its ends), velocities of a few rad/s."""
    q = [m.q_lo + (m.q_hi - m.q_lo) * rng.uniform(0.05, 0.95) for m in arm.muscles]
    return [*q, *rng.uniform(-3.0, 3.0, 2)]


def held_is_smooth(values: dict[str, float]) -> bool:
    """The holding pressures are 0.1 % of P_max away from both ends of [0, P_max] (no kink nearby)."""
    arm = arm_of(values)
    held = holding_pressures((values["q1_0"], values["q2_0"]), arm)
    margin = 1e-3 * arm.P_max
    return all(abs(v) > margin and abs(v - arm.P_max) > margin for v in held)


def start_values(fmu) -> dict[str, float]:
    return {v.name: float(v.start) for v in fmu.md.modelVariables if v.type == "Real" and v.start is not None}


def real_parameters(fmu) -> tuple[str, ...]:
    return tuple(v.name for v in fmu.md.modelVariables if v.causality == "parameter" and v.type == "Real")


@pytest.fixture
def plant(native_fmus: dict[str, Path], open_fmu):
    return open_fmu(native_fmus["SoftArmPlant"])


# ---------------------------------------------------------------------------------------------- tests
def test_every_unknown_and_known_against_central_differences_of_the_python_model(plant) -> None:
    """At POINTS seeded random points (parameters around their defaults, angles inside the joints'
    ranges, velocities of a few rad/s, pressures inside and outside [0, P_max], external torques; half of
    them with the holding pressures), each state is set by initializing with q*_0 and q*dot_0 set to it.
    Every unknown against every known, in initialization mode (inputs and parameters) and after it
    (states, inputs and parameters): the FMU's column against the extrapolated central differences of
    the Python model, within TOLERANCE of the row's scale."""
    fmu = plant
    rng = np.random.default_rng(20261223)
    defaults = start_values(fmu)
    parameters = real_parameters(fmu)
    start = tuple(defaults[n] for n in PRESSURES)
    phases = {
        "initialization mode": (True, (*PRESSURES, *TORQUES, *parameters)),
        "after initialization": (False, (*STATES, *PRESSURES, *TORQUES, *parameters)),
    }
    worst = {phase: 0.0 for phase in phases}
    worst_plain = {phase: 0.0 for phase in phases}
    entries = {phase: 0 for phase in phases}
    n_held = n_clipped = 0
    for k in range(POINTS):
        values = draw_parameters(rng, defaults, k)
        arm = arm_of(values)
        values.update(zip(INITIAL, draw_state(rng, arm), strict=True))
        values.update(zip(TORQUES, rng.uniform(-2.0, 2.0, 2), strict=True))
        held = k % 2 == 0 and held_is_smooth(values)  # else the host sets the pressures
        if not held:
            values.update({n: draw_pressure(rng, arm.P_max) for n in PRESSURES})
        n_held += held
        fmu.slave.reset()
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        fmu.set(**{n: values[n] for n in (*parameters, *TORQUES, *(() if held else PRESSURES))})
        held_pressures = None
        for phase, (initializing, knowns) in phases.items():
            if not initializing:
                held_pressures = tuple(applied_pressures(values, True, start))
                fmu.slave.exitInitializationMode()
                # the state is the initial state; new inputs, inside and outside [0, P_max]
                values.update(zip(STATES, (values[n] for n in INITIAL), strict=True))
                values.update({n: draw_pressure(rng, arm.P_max) for n in PRESSURES})
                values.update(zip(TORQUES, rng.uniform(-2.0, 2.0, 2), strict=True))
                fmu.set(**{n: values[n] for n in (*PRESSURES, *TORQUES)})
            J = fmu_jacobian(fmu, knowns)
            smooth = [n for n in knowns if not (initializing and held and n in PRESSURES)]
            if len(smooth) < len(knowns):
                # held: the applied pressures are the holding pressures, which the pressure inputs do
                # not enter (documented convention at the start values): derivative exactly 0
                assert np.all(J[:, [knowns.index(n) for n in PRESSURES]] == 0.0)
            columns = [knowns.index(n) for n in smooth]
            J_fd = central_differences(values, smooth, initializing, start, held_pressures)
            sizes = np.array([typical_size(n, values[n]) for n in smooth])
            y = unknowns(values, initializing, start, held_pressures)
            errors = scaled_errors(J[:, columns], J_fd, sizes, y)
            worst_index = np.unravel_index(np.argmax(errors), errors.shape)
            assert errors.max() <= TOLERANCE, (
                phase,
                k,
                UNKNOWNS[worst_index[0]],
                smooth[worst_index[1]],
                J[:, columns][worst_index],
                J_fd[worst_index],
            )
            worst[phase] = max(worst[phase], float(errors.max()))
            entries[phase] += errors.size
            # the plain relative error of the entries that are not near zero (1e-3 of their row's scale)
            large = (np.abs(J_fd) * sizes >= 1e-3 * row_scales(J_fd, sizes, y)[:, None]) & (J_fd != 0.0)
            plain = np.abs(J[:, columns] - J_fd)[large] / np.abs(J_fd[large])
            worst_plain[phase] = max(worst_plain[phase], float(plain.max()))
            if not initializing:
                n_clipped += sum(not 0.0 <= values[n] <= arm.P_max for n in PRESSURES)
    print(
        f"{POINTS} points ({n_held} with the holding pressures, {n_clipped} clipped pressure inputs after "
        f"initialization); largest scaled difference from central differences: "
        + ", ".join(f"{p}: {worst[p]:.2e} over {entries[p]} entries" for p in phases)
        + "; plain relative error of the entries above 1e-3 of their row's scale: "
        + ", ".join(f"{p}: {worst_plain[p]:.2e}" for p in phases)
    )
    assert n_held >= POINTS // 4 and n_clipped >= POINTS // 4  # both branches were exercised


def test_one_call_seeds_every_known_at_once(plant) -> None:
    """The derivative along a direction seeding many knowns is the Jacobian times that direction: one
    forward pass, not one per known. Both are computed in double precision from the same partials, so
    they differ only by the rounding of a sum of 33 products: 1e-12 of the sum of their magnitudes."""
    fmu = plant
    rng = np.random.default_rng(7)
    fmu.initialize(q1dot_0=0.7, q2dot_0=-1.3, tau_ext1=0.4)
    fmu.set(P1a=2e5, P1b=7e5, P2a=-1e4, P2b=3e5)  # one above P_max, one below 0
    knowns = (*STATES, *PRESSURES, *TORQUES, *real_parameters(fmu))
    J = fmu_jacobian(fmu, knowns)
    for _ in range(20):
        dv = rng.normal(size=len(knowns))
        combined = np.array(
            fmu.slave.getDirectionalDerivative(unknown_vrs(fmu), [fmu.vr[n] for n in knowns], list(dv))
        )
        assert np.all(np.abs(combined - J @ dv) <= 1e-12 * (np.abs(J) @ np.abs(dv)))
    # a known given twice: its seeds add up, as two columns of the same known would
    vr = fmu.vr["q2"]
    twice = fmu.slave.getDirectionalDerivative(unknown_vrs(fmu), [vr, vr], [0.25, 0.5])
    once = fmu.slave.getDirectionalDerivative(unknown_vrs(fmu), [vr], [0.75])
    assert twice == once  # 0.25 + 0.5 = 0.75 exactly: the same seed, the same pass


def test_the_value_parts_are_the_double_models_bit_for_bit(plant) -> None:
    """At rest, the torques, stiffnesses and accelerations are linear in the pressures, the external
    torques and g. Seeded along their own values, the forward pass's derivative repeats each value
    operation ((a, 0) * (b, b) = (ab, ab), (a, a) / (b, 0) = (a/b, a/b)), so it is the model's value to
    the bit when the dual numbers' value parts (lengths, base parameters, mass matrix, its determinant)
    are plant.c's, operation for operation; a value part computed in another order shows, and so does a
    derivative rule that rounds otherwise (the quotient rule (a'b - ab') / b^2 does). Compared with the
    outputs plant.c published (read through fmi2GetReal) and with the Python model's accelerations
    (plant.c's bit for bit, tests/native/test_same_numbers.py).
    Also bit for bit: the partials of a linear function, dS1/dP1a = 2 K R^2 l_a and dtau1/dP1a = K R
    phi_a, and der(q1) / q1dot = 1 (exact derivatives: no difference quotient gives these)."""
    fmu = plant
    rng = np.random.default_rng(11)
    defaults = start_values(fmu)
    parameters = real_parameters(fmu)
    start = tuple(defaults[n] for n in PRESSURES)
    direction = (*PRESSURES, *TORQUES, "g")
    for k in range(50):
        values = draw_parameters(rng, defaults, k + 10)
        arm = arm_of(values)
        values.update(zip(INITIAL, [*draw_state(rng, arm)[:2], 0.0, 0.0], strict=True))
        values.update({n: arm.P_max * rng.uniform(0.01, 0.99) for n in PRESSURES})
        values.update(zip(TORQUES, rng.uniform(-2.0, 2.0, 2), strict=True))
        fmu.slave.reset()
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        fmu.set(**{n: values[n] for n in (*parameters, *PRESSURES, *TORQUES)})
        for initializing in (True, False):
            if not initializing:
                fmu.slave.exitInitializationMode()
                values.update(zip(STATES, (values[n] for n in INITIAL), strict=True))
            d = fmu.slave.getDirectionalDerivative(
                unknown_vrs(fmu), [fmu.vr[n] for n in direction], [values[n] for n in direction]
            )
            model = unknowns(values, initializing, start)
            published = fmu.get("S1", "S2", "tau1", "tau2")  # plant.c's outputs (preview or published)
            assert published == list(model[4:8]), (k, initializing)
            # after initialization S and tau hold the pressures applied: no pressure, torque or g enters
            assert d[4:8] == (published if initializing else [0.0] * 4), (k, initializing)
            assert d[10:12] == list(model[10:12]), (k, initializing)  # der(q1dot), der(q2dot)
            # the partials of the outputs linear in the pressures, bit for bit (in initialization mode)
            column = fmu.slave.getDirectionalDerivative(unknown_vrs(fmu), [fmu.vr["P1a"]], [1.0])
            m = arm.joint1
            la, _ = muscle_lengths(values["q1_0"], m)
            assert column[4] == (2.0 * m.k * m.R * la if initializing else 0.0)
            assert column[6] == (m.k * (la * la - m.lmin * m.lmin) if initializing else 0.0)
            column = fmu.slave.getDirectionalDerivative(
                unknown_vrs(fmu), [fmu.vr["q1dot_0" if initializing else "q1dot"]], [1.0]
            )
            assert column[8] == 1.0 and column[2] == 1.0


def test_the_derivatives_follow_the_clipping(plant) -> None:
    """After initialization a pressure below 0 or above P_max has no effect on the unknowns (0); at
    P_max the applied pressure is P_max, whose own seed then carries the derivative. At an end of the
    range the FMU takes the input's branch (plant.c's clip returns the input there): derivative along
    the input as strictly inside."""
    fmu = plant
    fmu.initialize()
    p_max = fmu.get("P_max")[0]
    vrs = unknown_vrs(fmu)
    inside = {}
    for p1a in (-1.0, 0.0, 0.5 * p_max, p_max, 2.0 * p_max):
        fmu.set(P1a=p1a)
        along_input = fmu.slave.getDirectionalDerivative(vrs, [fmu.vr["P1a"]], [1.0])
        along_p_max = fmu.slave.getDirectionalDerivative(vrs, [fmu.vr["P_max"]], [1.0])
        inside[p1a] = along_input
        if 0.0 <= p1a <= p_max:
            assert any(along_input) and not any(along_p_max), p1a
        elif p1a > p_max:
            assert not any(along_input) and along_p_max == inside[0.5 * p_max], p1a
        else:
            assert not any(along_input) and not any(along_p_max), p1a
    # S and tau are linear in the applied pressure: the partial does not depend on where inside it is
    assert inside[0.0] == inside[0.5 * p_max] == inside[p_max]


#: fmi2GetDirectionalDerivative's C signature; arrays may be None (NULL)
_CALL = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t,
    ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t, ctypes.POINTER(fmi2Real), ctypes.POINTER(fmi2Real),
)  # fmt: skip


def call_raw(fmu, unknown, known, dv, out=None) -> tuple[int, list[float]]:
    """fmi2GetDirectionalDerivative called directly (None passes NULL, a missing array counts 1 entry);
    returns the status and dvUnknown (filled with -7.0 before the call)."""
    n_unknown = 1 if unknown is None else len(unknown)
    n_known = 1 if known is None else len(known)
    buffer = (fmi2Real * n_unknown)(*([-7.0] * n_unknown))
    u = None if unknown is None else (fmi2ValueReference * n_unknown)(*unknown)
    k = None if known is None else (fmi2ValueReference * n_known)(*known)
    v = None if dv is None else (fmi2Real * len(dv))(*dv)
    function = _CALL(ctypes.cast(fmu.slave.dll.fmi2GetDirectionalDerivative, ctypes.c_void_p).value)
    status = function(fmu.slave.component, u, n_unknown, k, n_known, v, buffer if out is None else out)
    return status, list(buffer)


def last_error(fmu) -> str:
    return fmu.messages(FMI_ERROR)[-1]


@pytest.mark.parametrize(
    ("unknown", "known", "dv", "message"),
    [
        pytest.param(
            ["P1a"], ["q1"], [1.0],
            r"unknown value reference 23 \(P1a\) is not allowed: the unknowns are the outputs q1, q2, q1dot, "
            r"q2dot, S1, S2, tau1, tau2 \(value references 29\.\.36\) and the state derivatives der\(q1\), "
            r"der\(q2\), der\(q1dot\), der\(q2dot\) \(37\.\.40\)",
            id="an-input-as-unknown",
        ),
        pytest.param(
            [41], ["q1"], [1.0], r"unknown value reference 41 \(no variable\) is not allowed", id="unknown-41"
        ),
        pytest.param(
            [2**32 - 1], ["q1"], [1.0], r"unknown value reference 4294967295 \(no variable", id="unknown-max"
        ),
        pytest.param(
            ["S1"], ["S2"], [1.0],
            r"known value reference 34 \(S2\) is not allowed: the knowns are the states q1, q2, q1dot, q2dot "
            r"\(value references 29\.\.32\), the inputs \(23\.\.28\) and the Real parameters \(0\.\.22\)",
            id="an-output-as-known",
        ),
        pytest.param(
            ["S1"], [37], [1.0], r"known value reference 37 \(der\(q1\)\) is not allowed", id="der-as-known"
        ),
        pytest.param(
            ["S1"], [999], [1.0], r"known value reference 999 \(no variable\) is not allowed", id="known-999"
        ),
        pytest.param(
            ["S1"], ["P1a"], [math.nan],
            r"dvKnown\[0\] = nan \(the seed of P1a\) is not allowed: the seeds must be finite",
            id="nan-seed",
        ),
    ],
)  # fmt: skip
def test_refused_value_references_and_seeds(plant, unknown, known, dv, message) -> None:
    fmu = plant
    fmu.initialize()
    u = [fmu.vr[n] if isinstance(n, str) else n for n in unknown]
    k = [fmu.vr[n] if isinstance(n, str) else n for n in known]
    status, out = call_raw(fmu, u, k, dv)
    assert status == FMI_ERROR
    assert out == [-7.0] * len(u)  # nothing written
    assert re.fullmatch(r"fmi2GetDirectionalDerivative: " + message + ".*", last_error(fmu)), last_error(fmu)
    # the instance is unharmed: the next call answers
    assert fmu.slave.getDirectionalDerivative([fmu.vr["q1"]], [fmu.vr["q1"]], [1.0]) == [1.0]


def test_a_state_is_no_known_in_initialization_mode(plant) -> None:
    fmu = plant
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative([fmu.vr["S1"]], [fmu.vr["q2dot"]], [1.0])
    assert last_error(fmu) == (
        "fmi2GetDirectionalDerivative: known value reference 32 (q2dot) is a state: in initialization mode "
        "the states are initial unknowns, q2dot = q2dot_0; seed the start values q1_0, q2_0, q1dot_0, "
        "q2dot_0 (value references 18..21) instead"
    )
    # the start values instead: der(q2) = q2dot_0
    assert fmu.slave.getDirectionalDerivative([N_VARIABLES + 1], [fmu.vr["q2dot_0"]], [1.0]) == [1.0]


def test_null_arrays_are_refused(plant) -> None:
    fmu = plant
    fmu.initialize()
    q1, s1 = fmu.vr["q1"], fmu.vr["S1"]
    assert call_raw(fmu, None, [q1], [1.0])[0] == FMI_ERROR
    assert (
        last_error(fmu) == "fmi2GetDirectionalDerivative: NULL array for 1 unknowns (vUnknown_ref, dvUnknown)"
    )
    status, _ = call_raw(fmu, [s1], [q1], [1.0], out=ctypes.POINTER(fmi2Real)())
    assert status == FMI_ERROR and "NULL array for 1 unknowns" in last_error(fmu)
    assert call_raw(fmu, [s1], None, [1.0])[0] == FMI_ERROR
    assert last_error(fmu) == "fmi2GetDirectionalDerivative: NULL array for 1 knowns (vKnown_ref, dvKnown)"
    assert call_raw(fmu, [s1], [q1], None)[0] == FMI_ERROR
    assert "NULL array for 1 knowns" in last_error(fmu)
    # no knowns: every derivative is 0; no unknowns: nothing to write
    assert fmu.slave.getDirectionalDerivative([s1, N_VARIABLES + 2], [], []) == [0.0, 0.0]
    assert fmu.slave.getDirectionalDerivative([], [q1], [1.0]) == []


def test_the_states_that_allow_the_call(plant) -> None:
    """FMI 2.0 (co-simulation): allowed in initialization mode, step complete, step failed, terminated
    and error (the FMU has no step canceled); not in instantiated."""
    fmu = plant
    vrs, q1 = unknown_vrs(fmu), fmu.vr["q1"]
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative(vrs, [fmu.vr["P1a"]], [1.0])
    assert last_error(fmu) == "fmi2GetDirectionalDerivative is not allowed in state 'instantiated'"
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    assert fmu.slave.getDirectionalDerivative([q1], [fmu.vr["q1_0"]], [1.0]) == [1.0]  # initialization mode
    fmu.slave.exitInitializationMode()
    assert fmu.slave.getDirectionalDerivative([q1], [q1], [1.0]) == [1.0]  # step complete
    fmu.set(tau_ext1=1e6)  # the joint leaves its range: the step fails
    with pytest.raises(FMICallException):
        fmu.slave.doStep(0.0, 1e-3)
    assert fmu.slave.getDirectionalDerivative([q1], [q1], [1.0]) == [1.0]  # step failed
    fmu.slave.terminate()
    assert fmu.slave.getDirectionalDerivative([q1], [q1], [1.0]) == [1.0]  # terminated
    # error after a failed exitInitializationMode, parameters valid (q1_0 outside the joint's range)
    fmu.slave.reset()
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set(q1_0=-1.0)
    with pytest.raises(FMICallException):
        fmu.slave.exitInitializationMode()
    assert fmu.slave.getDirectionalDerivative([q1], [q1], [1.0]) == [1.0]  # error
    # error with invalid parameters: there is no arm to differentiate
    fmu.slave.reset()
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set(m1=-1.0)
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative([q1], [fmu.vr["q1_0"]], [1.0])
    assert last_error(fmu) == (
        "fmi2GetDirectionalDerivative: the parameters are not valid: m1 = -1.0 is not allowed: it must be "
        "finite and > 0"
    )
    with pytest.raises(FMICallException):
        fmu.slave.exitInitializationMode()
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative([q1], [q1], [1.0])
    assert "the parameters are not valid: m1 = -1.0" in last_error(fmu)


def test_a_non_finite_point_is_refused(plant) -> None:
    fmu = plant
    fmu.initialize()
    fmu.set(P2b=math.inf)
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative(unknown_vrs(fmu), [fmu.vr["q1"]], [1.0])
    assert last_error(fmu) == (
        "fmi2GetDirectionalDerivative: P2b = inf is not finite: the derivatives are evaluated at finite "
        "states and inputs"
    )


@pytest.mark.parametrize("name", ["SoftArmController", "TorquePulse"])
def test_the_other_native_fmus_do_not_support_it(name: str, native_fmus, open_fmu) -> None:
    fmu = open_fmu(native_fmus[name])
    fmu.initialize()
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative([0], [0], [1.0])
    assert last_error(fmu) == f"fmi2GetDirectionalDerivative is not supported by {name}Native"


def test_the_pythonfmu_plant_does_not_support_it(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize()
    with pytest.raises(FMICallException):
        fmu.slave.getDirectionalDerivative([fmu.vr["S1"]], [fmu.vr["q1"]], [1.0])
    assert last_error(fmu) == "fmi2GetDirectionalDerivative is not supported by SoftArmPlant"


#: the calls of the memcheck run: every path of the C function (answers, refusals with their long
#: messages, NULL arrays), in a child process under valgrind
_MEMCHECK_CHILD = """
import ctypes, math, sys
import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Real, fmi2ValueReference

path = sys.argv[1]
md = fmpy.read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
n = len(md.modelVariables)
fmu = fmpy.instantiate_fmu(fmpy.extract(path), md, fmi_type="CoSimulation")
outputs = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
unknowns = [vr[x] for x in outputs] + [vr[f"der({x})"] for x in outputs[:4]]
parameters = [v.valueReference for v in md.modelVariables if v.causality == "parameter"]
inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
answers = []

def attempt(u, k, dv):
    try:
        answers.append(fmu.getDirectionalDerivative(u, k, dv))
    except FMICallException:
        answers.append(None)

attempt(unknowns, [vr["P1a"]], [1.0])
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
attempt(unknowns, parameters + inputs, [1.0] * len(parameters + inputs))
attempt(unknowns, [vr["q1"]], [1.0])
attempt([n], [0], [1.0])  # one past the last variable (the derivatives are the last four)
attempt(unknowns, [2**32 - 1], [1.0])
attempt(unknowns, [0], [math.nan])
fmu.exitInitializationMode()
knowns = parameters + inputs + [vr[x] for x in ("q1", "q2", "q1dot", "q2dot")]
attempt(unknowns, knowns, [0.5] * len(knowns))
attempt(unknowns * 3, knowns * 3, [0.25] * (3 * len(knowns)))
call = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t,
    ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t, ctypes.POINTER(fmi2Real), ctypes.POINTER(fmi2Real),
)(ctypes.cast(fmu.dll.fmi2GetDirectionalDerivative, ctypes.c_void_p).value)
one = (fmi2ValueReference * 1)(vr["q1"])
seed, out = (fmi2Real * 1)(1.0), (fmi2Real * 1)()
statuses = [call(fmu.component, None, 5, one, 1, seed, out), call(fmu.component, one, 1, None, 5, seed, out),
            call(fmu.component, one, 1, one, 1, None, out), call(fmu.component, one, 1, one, 1, seed, None)]
fmu.terminate()
fmu.freeInstance()
assert answers[0] is None and answers[1] is not None and answers[2:6] == [None] * 4, answers
assert answers[6] is not None and answers[7] is not None and statuses == [3, 3, 3, 3], statuses
print("clean")
"""


def test_every_path_under_valgrind(native_fmus, memcheck, tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "native_derivatives_call_sequences", Path(__file__).parents[1] / "fmus" / "test_call_sequences.py"
    )
    calls = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(calls)
    log = tmp_path / "memcheck.log"
    proc = memcheck.run([sys.executable, "-c", _MEMCHECK_CHILD, str(native_fmus["SoftArmPlant"])], log)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-3000:]
    # no invalid read or write and no access to freed memory
    assert calls.invalid_accesses(log) + memcheck.freed_memory_reports(log) == [], log.read_text()[-3000:]
