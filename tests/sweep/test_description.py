"""Sweep descriptions: every problem reported at once, one line each, before anything runs; sampling."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.study.sweep.description import SweepDescriptionError, load_sweep, study_names
from softarm.orchestrator.study.sweep.sampling import _uniforms, make_samples

BAD = """
base = "default"
set = { "experiment.stop" = 1.0 }
[grid]
"plant.mass1" = [1.0, 2.0]
"controller.Lambda1" = []
"controller.Lambda2" = ["fast"]
[random]
samples = 4
[random.parameters]
"plant.m2" = { relative = -0.2 }
"""


def test_every_problem_of_a_bad_description_is_one_line(built_fmus: Path, sweep_file) -> None:
    with pytest.raises(SweepDescriptionError) as info:
        load_sweep(sweep_file(BAD), built_fmus)
    problems = info.value.problems
    assert len(problems) == 5, problems
    expected = [
        ("grid.plant.mass1", "unknown parameter"),
        ("grid.controller.Lambda1", "empty axis"),
        ("grid.controller.Lambda2[0]", "Real parameter, got 'fast'"),
        ("random.seed", "missing"),
        ("random.parameters.plant.m2.relative", "must be > 0, got -0.2"),
    ]
    for (where, what), line in zip(sorted(expected), sorted(problems), strict=True):
        assert line.startswith(where) and what in line and "\n" not in line, line
    assert "did you mean" in problems[[p.startswith("grid.plant.mass1") for p in problems].index(True)]


def test_cli_refuses_a_bad_description_before_anything_runs(built_fmus: Path, sweep_file, tmp_path) -> None:
    out = tmp_path / "never"
    proc = subprocess.run(
        [sys.executable, "-m", "softarm", "sweep", str(sweep_file(BAD)), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr
    # the CLI's form for every check before a run: one line per problem, all problems at once
    lines = [line for line in proc.stderr.splitlines() if line.startswith("softarm sweep: ")]
    assert len(lines) == 5 and len(proc.stderr.splitlines()) == 5, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # checked before the output folder is touched


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ('[grid]\n"controller.stiffness_source" = [1, 2]', "String parameter, got 1"),
        ('[grid]\n"controller.geom_predict" = [0.5]', "Integer parameter, got 0.5"),
        (
            '[random]\nseed = 1\nsamples = 2\n[random.parameters]\n"plant.m1" = { distribution = "normal", '
            "mean = 1.2, std = 0 }",
            "std: the spread must be > 0",
        ),
        (
            '[random]\nseed = 1\nsamples = 0\n[random.parameters]\n"plant.m1" = { relative = 0.1 }',
            "random.samples: must be an integer >= 1",
        ),
        (
            '[random]\nseed = 1\nsamples = 2\n[random.parameters]\n"controller.stiffness_source" = '
            "{ relative = 0.1 }",
            "only Real parameters can be drawn",
        ),
        ('[grid]\nG = { scale = ["controller.Gamma1"], values = [0.5, -1] }', "scale factor must be"),
        ("", "nothing varies"),
        (  # 1e9 samples: refused before any is drawn (it allocated until memory ran out)
            '[random]\nseed = 1\nsamples = 1000000000\n[random.parameters]\n"plant.m1" = { relative = 0.1 }',
            "1000000000 samples: a sweep has at most 1000000",
        ),
        ('metrics = ["q1_err_mx_0_1"]\n[grid]\n"controller.Lambda1" = [5.0]', "unknown metric"),
    ],
)
def test_each_kind_of_problem_is_named(built_fmus: Path, sweep_file, body: str, fragment: str) -> None:
    text = f'base = "default"\nset = {{ "experiment.stop" = 1.0 }}\n{body}\n'
    with pytest.raises(SweepDescriptionError) as info:
        load_sweep(sweep_file(text), built_fmus)
    assert any(fragment in p for p in info.value.problems), info.value.problems


def test_shipped_studies_are_valid(built_fmus: Path) -> None:
    assert set(study_names()) >= {"robustness", "gains"}
    robust, _ = load_sweep("robustness", built_fmus)
    assert robust.size == 600 and robust.samples == 200 and len(robust.draws) == 8
    gains, _ = load_sweep("gains", built_fmus)
    assert gains.size == 20
    values = gains.expand(make_samples(gains)[-1].values)  # Lambda 40, Gamma scale 4
    assert values["controller.Lambda1"] == values["controller.Lambda2"] == 40.0
    assert values["controller.Gamma4"] == 4.0 * gains.nominal["controller.Gamma4"]  # exact: one product


def test_samples_are_deterministic_and_within_their_spread(built_fmus: Path) -> None:
    spec, _ = load_sweep("robustness", built_fmus)
    first, again = make_samples(spec), make_samples(spec)
    assert [s.values for s in first] == [s.values for s in again]  # exact equality: same seed
    m1 = np.array([s.values["plant.m1"] for s in first])
    nominal = spec.nominal["plant.m1"]
    assert np.all((m1 >= 0.8 * nominal) & (m1 <= 1.2 * nominal))
    # the three stiffness sources see the same 200 draws (common random numbers)
    assert [s.values["plant.K2"] for s in first[:200]] == [s.values["plant.K2"] for s in first[400:]]
    # Latin hypercube: each of the 200 strata of every column holds exactly one point
    u = _uniforms(spec)
    for j in range(u.shape[1]):
        assert sorted(np.floor(u[:, j] * 200).astype(int)) == list(range(200))
