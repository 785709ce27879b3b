"""Controller parameter defaults (docs/model.md: the default references and controller parameters) and
validation messages."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from softarm.controller.parameters import (
    ControllerParameterError,
    ControllerParameters,
    JointGeometry,
    SinusoidReference,
    StiffnessSchedule,
    default_gamma,
    true_pi_new,
)


def test_defaults_match_spec() -> None:
    p = ControllerParameters()
    # S8.4 prints Gamma to 6 significant digits
    np.testing.assert_allclose(
        p.Gamma, (13.1589, 0.235189, 0.762012, 14373.28, 814.812, 2.35189, 7.62012, 8148.12), rtol=5e-6
    )
    np.testing.assert_allclose(p.pihat0, 0.85 * np.array(true_pi_new()), rtol=1e-15)  # same product
    assert (p.Lambda, p.K_d, p.K_s, p.S_init, p.T) == (
        (10.0, 10.0),
        (1250.0, 400.0),
        (5.0, 5.0),
        (5.0, 3.0),
        1e-3,
    )
    assert p.k_hat_S == (1.6e-3, 1.6e-3) and p.P_max == 6e5
    assert (p.joint1.q_lo, p.joint1.q_hi) == (0.0, pytest.approx(1.875, rel=1e-14))  # (0.3-0.225)/0.04
    assert (p.stiffness_source, p.delay_compensation, p.reference_source) == (
        "measured_corrected",
        "none",
        "internal",
    )
    assert (p.geom_predict, p.nu_clamp, p.sd_feedforward) == (1, True, False)
    assert p.q_ref2 == SinusoidReference(0.95, 0.45, 0.7, math.pi / 3)
    assert p.S_ref2 == StiffnessSchedule(5.0, ((15.0, 12.0), (25.0, 5.0)))


def test_parameters_are_frozen_and_coerced() -> None:
    p = ControllerParameters(Lambda=[8, 9], Gamma=list(default_gamma()))
    assert p.Lambda == (8.0, 9.0) and isinstance(p.Gamma, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.T = 2e-3  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"Lambda": (10.0, 0.0)}, r"Lambda\[1\]=0\.0 is invalid: must be > 0"),
        ({"K_d": (-1.0, 400.0)}, r"K_d\[0\]=-1\.0 is invalid: must be > 0"),
        ({"K_s": (5.0,)}, r"K_s=\(5\.0,\) is invalid: must have exactly 2 entries"),
        ({"Gamma": (1.0,) * 7 + (0.0,)}, r"Gamma\[7\]=0\.0 is invalid: must be > 0"),
        ({"T": 0.0}, r"T=0\.0 is invalid: must be > 0"),
        ({"T": math.nan}, r"T=nan is invalid: must be finite"),
        ({"k_hat_S": (1.6e-3, -1.0)}, r"k_hat_S\[1\]=-1\.0 is invalid"),
        ({"P_max": 0.0}, r"P_max=0\.0 is invalid: must be > 0"),
        ({"pihat0": (1.0,) * 8 + (2.0,)}, r"pihat0=.* must have exactly 8 entries"),
        ({"stiffness_source": "sensor"}, r"stiffness_source='sensor' is invalid: must be one of 'estimate'"),
        (
            {"delay_compensation": "rk4"},
            r"delay_compensation='rk4' is invalid: must be one of 'none', 'euler', 'model'",
        ),
        (
            {"reference_source": "file"},
            r"reference_source='file' is invalid: must be one of 'internal', 'input'",
        ),
        ({"geom_predict": 2}, r"geom_predict=2 is invalid: must be 1"),
        ({"nu_clamp": "yes"}, r"nu_clamp='yes' is invalid: must be a bool"),
        (
            {"q_ref1": SinusoidReference(0.85, 0.9, 0.5)},
            r"q_ref1=.* reference spans \[-0\.05, 1\.75\] rad, which must lie inside the joint's "
            r"admissible range \(0, 1\.875\) rad",
        ),
        (
            {"joint2": JointGeometry(q_off=-0.94)},
            r"q_ref2=.* must lie inside the joint's admissible range \(-0\.94, 0\.935\) rad",
        ),
    ],
)
def test_invalid_parameters_name_value_and_rule(kwargs: dict, match: str) -> None:
    with pytest.raises(ControllerParameterError, match=match):
        ControllerParameters(**kwargs)


def test_input_references_skip_the_builtin_range_check() -> None:
    p = ControllerParameters(reference_source="input", q_ref1=SinusoidReference(0.85, 0.9, 0.5))
    assert p.reference_source == "input"


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: JointGeometry(R=0.0), r"R=0\.0 is invalid: must be > 0"),
        (lambda: JointGeometry(lmin=0.3, lmax=0.3), r"lmax=0\.3 is invalid: must be > lmin = 0\.3"),
        (lambda: SinusoidReference(0.8, 0.1, -1.0), r"frequency=-1\.0 is invalid: must be >= 0 Hz"),
        (lambda: StiffnessSchedule(0.0), r"initial=0\.0 is invalid: must be > 0"),
        (
            lambda: StiffnessSchedule(5.0, ((2.0, 6.0), (1.0, 7.0))),
            r"switches\[1\]\.t_switch=1\.0 is invalid: must be >= the previous switch time 2\.0 s",
        ),
        (
            lambda: StiffnessSchedule(5.0, ((2.0, -6.0),)),
            r"switches\[0\]\.value=-6\.0 is invalid: must be > 0",
        ),
    ],
)
def test_invalid_component_parameters(factory, match: str) -> None:
    with pytest.raises(ControllerParameterError, match=match):
        factory()
