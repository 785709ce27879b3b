"""TorquePulse: the pulse math, and the FMU against it."""

from __future__ import annotations

from pathlib import Path

import pytest
from fmpy.validation import validate_fmu
from softarm.stimuli.pulse import Pulse, PulseParameterError


def test_pulse_is_right_continuous() -> None:
    p = Pulse(start=1.0, duration=0.5, amplitude=2.0)
    assert [p.value(t) for t in (0.999, 1.0, 1.499, 1.5)] == [0.0, 2.0, 2.0, 0.0]  # exact edges
    with pytest.raises(PulseParameterError, match=r"duration = -1.0 s is not allowed: it must be >= 0"):
        Pulse(duration=-1.0)
    repeated = Pulse(start=1.0, duration=0.5, amplitude=2.0, period=10.0)
    assert [repeated.value(t) for t in (10.9, 11.0, 11.25, 11.5, 21.0)] == [0.0, 2.0, 2.0, 0.0, 2.0]
    with pytest.raises(PulseParameterError, match=r"period = 0\.2 s is not allowed"):
        Pulse(duration=0.5, period=0.2)


def test_pulse_fmu_follows_the_math(tmp_path: Path, fmu_dir: Path, open_fmu) -> None:
    from softarm.fmus.build import build_fmu, fmu_spec

    fmu_path = build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    assert validate_fmu(str(fmu_path)) == []
    fmu = open_fmu(fmu_path)
    fmu.initialize(start=0.005, duration=0.003, amplitude1=0.5, amplitude2=-0.25)
    h, pulse1 = 1e-3, Pulse(0.005, 0.003, 0.5)
    seen = [fmu.get("tau1", "tau2")]
    for k in range(10):
        fmu.slave.doStep(k * h, h)
        seen.append(fmu.get("tau1", "tau2"))
    # output at t_k is the value on [t_k, t_k+1): the same comparison as Pulse.value at t_k
    assert [s[0] for s in seen] == [pulse1.value(k * h) for k in range(11)]
    assert [s[1] for s in seen] == [-0.5 * v for v in (s[0] for s in seen)]
