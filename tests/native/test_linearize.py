"""The linearisation (``orchestrator.linearize``, ``softarm.linearize``, ``softarm linearize``) of the native
plant, against central differences of two independent computations of the same model.

The matrices come from the FMU's ``fmi2GetDirectionalDerivative``. They are compared with central
differences of (a) the same FMU's ``fmi2GetDerivatives``/``fmi2GetReal`` in continuous-time mode
(driven through fmpy here, not through the code under test) and (b) the pure Python model of ``plant/``
(``state_derivative``, ``joint_torque``, ``joint_stiffness``), at the initial posture and at seeded
random points across the admissible ranges. In Model Exchange the outputs S and tau hold the pressures
sampled at the last event (as in co-simulation those of the last step), so both references keep the
point's pressures for them: no output depends on an input directly (D = 0), as the ModelStructure says.

Tolerance of the comparison (:data:`TOLERANCE`): each entry J[i, j] is compared as the change of unknown
i for a typical change of known j (:data:`KNOWN_SCALES`: 1 rad, 1 rad/s, 1e5 Pa, 1 N.m), relative to the
largest such change of row i. The central differences use the step 1e-5 of that scale; their error is a
truncation of order (1e-5)^2 of the row's third derivative plus a rounding of order 1e-16/1e-5 of the
row's values, both below 1e-8 of the row's scale here, so 1e-6 leaves a margin of 100 while any wrong
derivative term (a missing chain-rule factor, a sign) would be off by order 1.
"""

from __future__ import annotations

import json
import math
import shutil
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.errors import LinearizationError
from softarm.orchestrator.linearize import Linearization, linear_variables, linearize
from softarm.plant.actuator import joint_stiffness, joint_torque
from softarm.plant.dynamics import mass_matrix
from softarm.plant.parameters import ArmParameters
from softarm.plant.simulate import state_derivative

import softarm

STATES = ("q1", "q2", "q1dot", "q2dot")
INPUTS = ("P1a", "P1b", "P2a", "P2b", "tau_ext1", "tau_ext2")
OUTPUTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
#: the typical change of each known (states, then inputs) over which an entry is compared
KNOWN_SCALES = np.array([1.0, 1.0, 1.0, 1.0, 1e5, 1e5, 1e5, 1e5, 1.0, 1.0])
#: central-difference step, as a fraction of the known's scale (see the module docstring)
STEP = 1e-5
#: largest difference, relative to the row's scale (see the module docstring)
TOLERANCE = 1e-6
#: seeded random points (rng seed, count)
SEED, RANDOM_POINTS = 20260, 40


# ------------------------------------------------------------------------------------- references
class PlantME:
    """The native plant as a Model Exchange instance driven through fmpy: f(x, u) and g(x, u)."""

    def __init__(self, path: Path) -> None:
        import fmpy
        from fmpy.fmi2 import FMU2Model

        self.md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzipped = fmpy.extract(str(path))
        self.model = FMU2Model(
            guid=self.md.guid,
            unzipDirectory=self.unzipped,
            modelIdentifier=self.md.modelExchange.modelIdentifier,
            instanceName="reference",
        )
        self.model.instantiate()
        self.model.setupExperiment(startTime=0.0)
        self.model.enterInitializationMode()
        self.model.exitInitializationMode()
        while self.model.newDiscreteStates()[0]:
            pass
        self.model.enterContinuousTimeMode()

    def sample(self, x: np.ndarray, u: np.ndarray) -> None:
        """The states x, then an event with the inputs u: the pressures the outputs S and tau hold."""
        from fmpy.fmi2 import fmi2Real

        self.model.setContinuousStates((fmi2Real * 4)(*x.tolist()), 4)
        self.model.enterEventMode()
        self.model.setReal([self.vr[n] for n in INPUTS], u.tolist())
        while self.model.newDiscreteStates()[0]:
            pass
        self.model.enterContinuousTimeMode()

    def evaluate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``[der(x), y]`` at (x, u) in continuous-time mode (S and tau at the pressures sampled last)."""
        from fmpy.fmi2 import fmi2Real

        self.model.setContinuousStates((fmi2Real * 4)(*x.tolist()), 4)
        self.model.setReal([self.vr[n] for n in INPUTS], u.tolist())
        dx = (fmi2Real * 4)()
        self.model.getDerivatives(dx, 4)
        y = self.model.getReal([self.vr[n] for n in OUTPUTS])
        return np.array([*dx, *y])

    def differences(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Central differences at (x, u), with u sampled there."""
        self.sample(x, u)
        return central_differences(self.evaluate, x, u)

    def close(self) -> None:
        self.model.terminate()
        self.model.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


def python_model(x: np.ndarray, u: np.ndarray, arm: ArmParameters, sampled: np.ndarray) -> np.ndarray:
    """``[der(x), y]`` of the pure Python plant: y = (q, qdot, S = joint_stiffness, tau = joint_torque),
    S and tau at the ``sampled`` pressures."""
    q, P, tau_ext = x[:2], u[:4], u[4:]
    S, tau = joint_stiffness(q, sampled[:4], arm), joint_torque(q, sampled[:4], arm)
    return np.array([*state_derivative(x, P, tau_ext, arm), *x, *S, *tau])


def python_differences(x: np.ndarray, u: np.ndarray, arm: ArmParameters) -> np.ndarray:
    """Central differences of :func:`python_model` at (x, u), with u sampled there."""
    return central_differences(lambda x_, u_: python_model(x_, u_, arm, u), x, u)


def central_differences(f, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``d[der(x), y]/d[x, u]`` (12 x 10) by central differences of ``f(x, u)``."""
    point = np.concatenate([x, u])
    columns = []
    for j, scale in enumerate(KNOWN_SCALES):
        h = STEP * scale
        up, down = point.copy(), point.copy()
        up[j] += h
        down[j] -= h
        columns.append((f(up[:4], up[4:]) - f(down[:4], down[4:])) / (2.0 * h))
    return np.array(columns).T


def stacked(lin: Linearization) -> np.ndarray:
    """``[[A, B], [C, D]]``."""
    return np.block([[lin.A, lin.B], [lin.C, lin.D]])


def row_relative_error(exact: np.ndarray, reference: np.ndarray) -> float:
    """Largest ``|exact - reference|`` of a row, each entry times its known's scale, relative to the row's
    largest scaled reference entry (the measure of the module docstring)."""
    scaled_error = np.abs(exact - reference) * KNOWN_SCALES
    row_scale = np.max(np.abs(reference) * KNOWN_SCALES, axis=1, keepdims=True)
    return float(np.max(scaled_error / np.where(row_scale > 0, row_scale, 1.0)))


def random_points(arm: ArmParameters, n: int, seed: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(x, u) inside the admissible ranges: each joint 0.05 rad inside its range, velocities in
    [-3, 3] rad/s, pressures in [2 %, 98 %] of P_max (away from the clipping kinks), torques in
    [-1, 1] N.m."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = [rng.uniform(m.q_lo + 0.05, m.q_hi - 0.05) for m in arm.muscles]
        qdot = rng.uniform(-3.0, 3.0, 2)
        P = rng.uniform(0.02 * arm.P_max, 0.98 * arm.P_max, 4)
        tau = rng.uniform(-1.0, 1.0, 2)
        yield np.array([*q, *qdot]), np.array([*P, *tau])


@pytest.fixture(scope="module")
def plant(native_fmus: dict[str, Path]) -> Path:
    return native_fmus["SoftArmPlant"]


@pytest.fixture(scope="module")
def reference(plant: Path) -> Iterator[PlantME]:
    model = PlantME(plant)
    yield model
    model.close()


ARM = ArmParameters()  # the FMU's parameter start values (its variables are generated from this class)


# ------------------------------------------------------------------------------------- the numbers
def test_the_variables_are_read_from_the_model_description(plant: Path) -> None:
    found = linear_variables(plant)
    assert [v.name for v in found.states] == list(STATES)
    assert [v.name for v in found.derivatives] == [f"der({n})" for n in STATES]
    assert [v.name for v in found.inputs] == list(INPUTS)
    assert [v.name for v in found.outputs] == list(OUTPUTS)


def test_the_derivative_attribute_is_read_as_fmpy_reads_it(plant: Path) -> None:
    from fmpy import read_model_description
    from softarm.orchestrator.interface import fmu_interface

    theirs = {
        v.name: v.derivative.name if v.derivative else None
        for v in read_model_description(str(plant)).modelVariables
    }
    mine = {name: v.derivative for name, v in fmu_interface(plant).variables.items()}
    assert mine == theirs
    assert mine["der(q2dot)"] == "q2dot"


def test_at_the_initial_posture_the_matrices_equal_central_differences(
    plant: Path, reference: PlantME
) -> None:
    lin = linearize(plant)
    x = np.array([lin.point.states[n] for n in STATES])
    u = np.array([lin.point.inputs[n] for n in INPUTS])
    # q1_0 ... q2dot_0 at rest: the start texts of the model description hold 16 digits, the FMU's own
    # value may be the next double (2.3e-16 rad)
    assert np.allclose(x, [0.85, 1.339711431702997, 0.0, 0.0], rtol=0.0, atol=1e-15) and not x[2:].any()
    exact = stacked(lin)
    of_fmu = reference.differences(x, u)
    of_python = python_differences(x, u, ARM)
    assert row_relative_error(exact, of_fmu) <= TOLERANCE
    assert row_relative_error(exact, of_python) <= TOLERANCE


def test_at_random_points_the_matrices_equal_central_differences(plant: Path, reference: PlantME) -> None:
    worst = {"fmu": 0.0, "python": 0.0}
    for x, u in random_points(ARM, RANDOM_POINTS, SEED):
        lin = linearize(plant, x, u)
        assert np.array_equal([lin.point.states[n] for n in STATES], x)  # set as given (identity)
        exact = stacked(lin)
        worst["fmu"] = max(worst["fmu"], row_relative_error(exact, reference.differences(x, u)))
        worst["python"] = max(worst["python"], row_relative_error(exact, python_differences(x, u, ARM)))
    assert max(worst.values()) <= TOLERANCE, worst


def test_the_structure_of_the_matrices_is_the_model_s(plant: Path) -> None:
    """Identities of the model, each exact or to rounding (1e-12 relative: one formula evaluated in two
    orders): q' = qdot, y's q and qdot are the states, dtau_i/dq_i = -S_i (the stiffness is the torque's
    slope, docs/model.md), d der(qdot)/d tau_ext = B(q)^-1."""
    x, u = next(random_points(ARM, 1, SEED + 1))
    lin = linearize(plant, x, u)
    assert lin.A[:2].tolist() == [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    assert lin.C[:4].tolist() == np.eye(4).tolist() and not lin.D[:4].any()
    S = lin.output_values[4:6]
    slopes = np.array([lin.C[6, 0], lin.C[7, 1]])
    assert np.allclose(slopes, -S, rtol=1e-12, atol=0.0), (slopes, S)
    inverse_mass = np.linalg.inv(mass_matrix(x[:2], ARM))
    assert np.allclose(lin.B[2:, 4:], inverse_mass, rtol=1e-12, atol=1e-12 * np.abs(inverse_mass).max())
    by_name = lin.submatrix(["der(q1dot)", "der(q2dot)"], ["tau_ext1", "tau_ext2"])
    assert np.array_equal(by_name, lin.B[2:, 4:])  # the same entries (identity)
    assert np.array_equal(
        lin.submatrix(["tau2", "der(q1)"], ["P2b", "q1dot"]), [[lin.D[7, 3], 0.0], [0.0, 1.0]]
    )
    with pytest.raises(LinearizationError, match="'S3' is not a row"):
        lin.submatrix(["S3"], ["q1"])
    with pytest.raises(LinearizationError, match="'S1' is not a column"):
        lin.submatrix(["S1"], ["S1"])


def test_what_the_model_structure_leaves_out_is_zero(plant: Path) -> None:
    """Every entry of [[A, B], [C, D]] for a pair the ModelStructure declares no dependency of is 0
    (exactly: the FMU computes no such term), and every declared one is not, at a random point."""
    from softarm.orchestrator.interface import fmu_interface

    interface = fmu_interface(plant)
    declared = {u.name: set(u.dependencies or ()) for u in (*interface.derivatives, *interface.outputs)}
    x, u = next(random_points(ARM, 1, SEED + 4))
    lin = linearize(plant, x, u)
    rows, columns = [*lin.derivative_names, *lin.outputs], [*lin.states, *lin.inputs]
    for i, row in enumerate(stacked(lin)):
        for j, value in enumerate(row):
            assert (value != 0.0) == (columns[j] in declared[rows[i]]), (rows[i], columns[j], value)


def test_s_and_tau_hold_the_sampled_pressures(plant: Path, reference: PlantME) -> None:
    """In Model Exchange S and tau hold the pressures sampled at the last event (the FMU's outputs do
    not move when a pressure input is set in continuous-time mode, and the ModelStructure declares that
    they depend on no input): their rows of D are 0, as the central differences of the FMU's own
    outputs show (exactly 0: the same value twice)."""
    x, u = next(random_points(ARM, 1, SEED + 5))
    lin = linearize(plant, x, u)
    assert not reference.differences(x, u)[8:, 4:].any()  # the FMU's outputs: no feedthrough
    assert not lin.D.any()


def test_the_eigenvalues_are_those_of_a(plant: Path) -> None:
    """Independent of how they were computed: their sum is the trace of A and their product its
    determinant (1e-9 relative: a 4x4 eigenproblem loses a few digits), and A - lambda I is singular for
    each (smallest singular value below 1e-9 of |A|)."""
    for x, u in random_points(ARM, 5, SEED + 2):
        lin = linearize(plant, x, u)
        eig, A = lin.eigenvalues, lin.A
        scale = np.linalg.norm(A, 2)
        assert len(eig) == 4
        assert abs(eig.sum() - np.trace(A)) <= 1e-9 * scale
        assert abs(np.prod(eig) - np.linalg.det(A)) <= 1e-9 * scale**4
        for value in eig:
            assert np.linalg.svd(A - value * np.eye(4), compute_uv=False)[-1] <= 1e-9 * scale


def test_at_rest_at_the_holding_pressures_the_plant_is_an_undamped_oscillator(plant: Path) -> None:
    """At the initial posture, at rest, with the start pressures (those that hold it): der(x) = 0 (to the
    holding solver's residual, 1e-9 rad/s^2), and the arm has no damping: A = [[0, I], [-K, 0]] has two
    imaginary pairs +-j w (real parts below 1e-9 of |lambda|)."""
    lin = linearize(plant)
    assert np.abs(lin.derivatives).max() <= 1e-9
    assert np.abs(lin.eigenvalues.real).max() <= 1e-9 * np.abs(lin.eigenvalues).max()
    frequencies = np.sort(lin.eigenvalues.imag[lin.eigenvalues.imag > 0])
    assert len(frequencies) == 2
    K = -lin.A[2:, :2]
    assert np.allclose(np.sort(np.sqrt(np.linalg.eigvals(K).real)), frequencies, rtol=1e-9)


# ------------------------------------------------------------------------------------- the record
def test_the_record_is_frozen_named_and_readable(plant: Path) -> None:
    lin = linearize(plant, parameters={"m2": 0.9}, label="a test point")
    with pytest.raises(ValueError):
        lin.A[0, 0] = 1.0
    assert lin.units["q1"] == "rad" and lin.units["P1a"] == "Pa" and lin.units["S1"] == "N.m/rad"
    assert lin.units["der(q1dot)"] == "rad/s2"
    assert lin.point.parameters == {"m2": 0.9}
    text = str(lin)
    for piece in (
        "A = d der(x)/dx",
        "D = dy/du",
        "eigenvalues of A",
        "natural frequency",
        "a test point",
        "m2 = 0.9",
    ):
        assert piece in text, text
    data = json.loads(json.dumps(lin.to_dict()))
    assert np.array_equal(np.array(data["A"]), lin.A)
    assert data["states"] == list(STATES) and len(data["eigenvalues"]) == 4


def test_a_clipped_pressure_is_said(plant: Path) -> None:
    lin = linearize(plant, inputs={"P1a": 7e5})  # above P_max = 6e5 Pa
    assert lin.point.inputs["P1a"] == 7e5  # the input as set; the FMU applies it clipped and says so
    assert any("P1a" in w and "clipped" in w for w in lin.warnings), lin.warnings
    assert "the FMU warned" in str(lin)


def test_parameters_change_the_matrices_as_the_python_model_says(plant: Path) -> None:
    heavier = ArmParameters(m2=1.1)
    x, u = next(random_points(heavier, 1, SEED + 3))
    lin = linearize(plant, x, u, {"m2": 1.1})
    assert row_relative_error(stacked(lin), python_differences(x, u, heavier)) <= TOLERANCE


# ------------------------------------------------------------------------------------- refusals
def test_an_fmu_without_model_exchange_is_refused(plant_fmu: Path) -> None:
    with pytest.raises(LinearizationError, match="Model Exchange"):
        linearize(plant_fmu)


def test_an_fmu_without_directional_derivatives_is_refused(plant: Path, tmp_path: Path) -> None:
    copy = tmp_path / "NoDerivatives.fmu"
    with zipfile.ZipFile(plant) as src, zipfile.ZipFile(copy, "w", zipfile.ZIP_DEFLATED) as out:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                me = text[text.index("<ModelExchange") : text.index("/>", text.index("<ModelExchange"))]
                data = text.replace(me, me.replace('providesDirectionalDerivative="true"', "")).encode()
            out.writestr(info, data)
    with pytest.raises(LinearizationError, match="directional derivatives"):
        linearize(copy)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"states": {"q3": 1.0}}, "'q3' is not a state of SoftArmPlantNative.fmu"),
        ({"states": [0.8, 1.3, 0.0]}, "3 state value.s. given; SoftArmPlantNative.fmu has 4"),
        ({"inputs": {"P1": 1e5}}, "'P1' is not an input .*did you mean"),
        ({"inputs": {"q1": 1e5}}, "'q1' is not an input"),
        ({"inputs": [1e5] * 5}, "5 input value.s. given; SoftArmPlantNative.fmu has 6"),
        ({"parameters": {"m3": 1.0}}, "'m3' is not a parameter"),
        ({"states": [0.8, math.nan, 0.0, 0.0]}, "state q2 = nan: give a finite number"),
        ({"inputs": {"P2b": math.inf}}, "input P2b = inf: give a finite number"),
        ({"inputs": {"P2b": "1e5"}}, "input P2b = '1e5': give a finite number"),
        ({"parameters": {"m2": math.nan}}, "parameter m2 = nan"),
        ({"time": math.nan}, "time = nan"),
        ({"states": [1.9, 1.0, 0.0, 0.0]}, "q1 = 1.9 rad left its admissible range"),
    ],
)
def test_a_bad_operating_point_is_refused(plant: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(LinearizationError, match=message):
        linearize(plant, **kwargs)


# ------------------------------------------------------------------------------ the API and the command
@pytest.fixture(scope="module")
def fmu_env(fmu_dir: Path, native_fmus: dict[str, Path]) -> Iterator[Path]:
    """The session's FMU folder (with the native plant) found through SOFTARM_FMU_DIR."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
        yield fmu_dir


@pytest.fixture(scope="module")
def short_run(fmu_env: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """0.3 s of the default study (the pythonfmu FMUs: the run's plant need not be the one linearised),
    written by ``softarm.run(..., out=)``."""
    out = tmp_path_factory.mktemp("linearize") / "run"
    softarm.run("default", set={"experiment.stop": 0.3}, companion=False, out=out)
    return out


def test_the_api_defaults_to_the_native_plant(fmu_env: Path, plant: Path) -> None:
    lin = softarm.linearize([0.9, 1.2, 0.1, -0.2], [1e5, 8e4, 6e4, 5e4], tau_ext=[0.1, 0.0])
    same = linearize(
        plant, [0.9, 1.2, 0.1, -0.2], dict(zip(INPUTS, [1e5, 8e4, 6e4, 5e4, 0.1, 0.0], strict=True))
    )
    assert lin.fmu == plant
    assert np.array_equal(stacked(lin), stacked(same))  # one code path (identity)


def test_a_time_of_a_run_takes_the_recorded_state_and_pressures(fmu_env: Path, short_run: Path) -> None:
    study = softarm.load(short_run)
    row = study.table.iloc[150]  # t = 0.15 s
    lin = softarm.linearize(run=short_run, time=0.1502)  # the nearest row
    assert lin.point.time == row["time"] == pytest.approx(0.15, abs=1e-12)
    assert [lin.point.states[n] for n in STATES] == [row[f"plant.{n}"] for n in STATES]
    assert [lin.point.inputs[n] for n in INPUTS] == [row[f"plant.{n}"] for n in INPUTS]
    plant = next(c for c in study.main.system.components if c.name == "plant")
    assert lin.point.parameters["q1dot_0"] == plant.parameters["q1dot_0"]  # the run's plant parameters
    given = softarm.linearize([row[f"plant.{n}"] for n in STATES], [row[f"plant.{n}"] for n in INPUTS[:4]])
    assert np.array_equal(stacked(lin), stacked(given))  # the same point given as numbers (identity)
    assert "at t = 0.15 s" in lin.label
    in_memory = softarm.linearize(run=study, time=0.15)
    assert np.array_equal(stacked(in_memory), stacked(lin))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"time": 1.0}, "give run= too"),
        ({"run": "x"}, "run= needs time="),
        ({"run": "x", "time": 1.0, "state": [0.8, 1.3, 0.0, 0.0]}, "not both"),
        ({"state": [0.8, 1.3]}, "state: 2 value.s. given, 4 expected"),
        ({"pressures": 5.0}, "give 4 numbers"),
        ({"set": ["m2=1"]}, "give a dict of plant parameters"),
    ],
)
def test_the_api_refuses_a_bad_point(fmu_env: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(softarm.ApiError, match=message):
        softarm.linearize(**kwargs)


def test_a_time_outside_the_run_is_refused(fmu_env: Path, short_run: Path) -> None:
    with pytest.raises(softarm.ApiError, match="outside"):
        softarm.linearize(run=short_run, time=5.0)


def test_the_command_prints_writes_json_and_exits_with_its_status(
    fmu_env: Path, short_run: Path, plant_fmu: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from softarm.orchestrator.study.app.cli import main

    out = tmp_path / "lin.json"
    argv = ["linearize", "--results", str(short_run), "--time", "0.2", "--json", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "eigenvalues of A" in printed and f"wrote {out}" in printed
    data = json.loads(out.read_text(encoding="utf-8"))
    assert np.array_equal(np.array(data["B"]), softarm.linearize(run=short_run, time=0.2).B)
    assert main(["linearize", "--state", "0.9", "1.2", "0", "0", "--set", "plant.m2=1.1"]) == 0
    assert "m2 = 1.1" in capsys.readouterr().out
    failures = [
        (["linearize", "--fmu", str(plant_fmu)], 1, "Model Exchange"),
        (["linearize", "--set", "m3=1"], 1, "'m3' is not a parameter"),
        (["linearize", "--pressures", "1e5", "1e5", "1e5", "nan"], 1, "P2b = nan"),
        (["linearize", "--results", str(short_run), "--time", "9"], 1, "outside"),
        (["linearize", "--time", "1"], 2, "go together"),
        (
            ["linearize", "--results", str(short_run), "--time", "0.1", "--state", "1", "1", "0", "0"],
            2,
            "either",
        ),
        (["linearize", "--set", "m2"], 2, "PARAM=VALUE"),
    ]
    for args, status, said in failures:
        assert main(args) == status, args
        assert said in capsys.readouterr().err, args
    with pytest.raises(SystemExit) as usage:  # argparse: two numbers where four are needed
        main(["linearize", "--state", "1", "2"])
    assert usage.value.code == 2
