"""The named metrics of one run, shared by ``softarm verify`` and ``softarm sweep``.

:func:`evaluate` is the one function that turns a run's exchange table (docs/model.md: the exchange format)
into the acceptance
checks AC1-AC10 (:func:`orchestrator.study.acceptance.run_checks`) and the named metrics of :data:`METRICS`;
``verify`` prints its checks, a sweep keeps its metrics as the columns of its result table.

Metric names and units (``{w}`` is a window ``a_b`` in seconds, e.g. ``30_40``; the default window is
the last 10 s of the run, closed at both ends as AC3's ``[30, 40]``):

``q1_err_max_{w}``, ``q2_err_max_{w}``
    max |q_d - q| over the window [rad] (AC3's value for ``[30, 40]``).
``q1_err_rms_{w}``, ``q2_err_rms_{w}``
    RMS of q_d - q over the window [rad].
``S1_err_settled``, ``S2_err_settled``
    max |S - S_d| / S_d outside [t_s, t_s + 2 s) of every switch and of t0 [1] (AC4's value).
``P_max``, ``P_min``
    highest and lowest commanded pressure [Pa].
``n_saturated``, ``n_nu_clamped``
    the controller's counters at the end (samples with a clipped pressure / an active nu-clamp); NaN
    when the run did not record them.
``saturated``
    1.0 if any pressure was clipped (``n_saturated > 0``), else 0.0.
``pihat_err_final``
    max_j |pihat_j / Pi_j - 1| at the last row, Pi from the plant's true parameters [1].
``AC1`` ... ``AC10`` (not AC7, which needs run B)
    1.0 passed, 0.0 failed, NaN where the check does not apply to this run (AC1-AC3 need 40 s from t0,
    AC5 a stiffness step).
``AC_all``
    1.0 if every applicable check passed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...controller.parameters import ControllerParameters
from .acceptance import CheckResult, _ordered, _window, run_checks
from .direct import EXCHANGE_COLUMNS

__all__ = ["METRICS", "Evaluation", "default_windows", "evaluate", "metric_names"]

#: metrics independent of the windows, in table order
METRICS = (
    "S1_err_settled",
    "S2_err_settled",
    "P_max",
    "P_min",
    "n_saturated",
    "n_nu_clamped",
    "saturated",
    "pihat_err_final",
    "AC1",
    "AC2",
    "AC3",
    "AC4",
    "AC5",
    "AC6",
    "AC8",
    "AC9",
    "AC10",
    "AC_all",
)
_WINDOWED = ("q1_err_max", "q2_err_max", "q1_err_rms", "q2_err_rms")


@dataclass(frozen=True)
class Evaluation:
    """The checks and the named metrics of one run.

    Attributes
    ----------
    checks
        AC1 ... AC10 as :func:`orchestrator.study.acceptance.run_checks` returns them.
    metrics
        Metric name -> value (see the module docstring for names and units).
    """

    checks: list[CheckResult]
    metrics: dict[str, float]


def default_windows(start: float, stop: float) -> tuple[tuple[float, float], ...]:
    """The default error window: the last 10 s of ``[start, stop]`` (all of it if shorter) [s]."""
    return ((max(start, stop - 10.0), stop),)


def _window_tag(window: tuple[float, float]) -> str:
    return "_".join(f"{v:g}".replace("-", "m") for v in window)


def metric_names(windows: Sequence[tuple[float, float]]) -> tuple[str, ...]:
    """All metric names for these error windows, in table order."""
    return tuple(f"{m}_{_window_tag(w)}" for w in windows for m in _WINDOWED) + METRICS


def evaluate(
    run_a: np.ndarray,
    run_b: np.ndarray | None = None,
    *,
    params: ControllerParameters | None = None,
    pi_true: tuple[float, ...] | None = None,
    counters: tuple[float, float] | None = None,
    windows: Sequence[tuple[float, float]] | None = None,
) -> Evaluation:
    """AC1-AC10 and the named metrics of one run.

    Parameters
    ----------
    run_a : numpy.ndarray, shape (rows, 23)
        Exchange table of the run (docs/model.md: the exchange format).
    run_b : numpy.ndarray, optional
        Constant-stiffness twin for AC7 (``verify``); sweeps pass none.
    params : ControllerParameters, optional
        The controller's parameters (``T``, ``K_s``, ``S_init``, joint ranges); default: the values of
        docs/model.md.
    pi_true : tuple of 8 float, optional
        True ``Pi_new`` of the plant that ran (AC9, ``pihat_err_final``); default: the plant's defaults
        (docs/model.md).
    counters : (float, float), optional
        The controller's ``n_nu_clamped`` and ``n_saturated`` at the end; NaN metrics without them.
    windows : sequence of (a, b), optional
        Error windows [s]; default :func:`default_windows`.

    Returns
    -------
    Evaluation
    """
    a = np.asarray(run_a, dtype=float)
    clamped, saturated = (None, None) if counters is None else (int(counters[0]), int(counters[1]))
    checks = run_checks(a, run_b, params=params, pi_true=pi_true, n_nu_clamped=clamped, n_saturated=saturated)
    cp = ControllerParameters() if params is None else params
    t = a[:, 0]
    t0, t1 = float(t[0]), float(t[-1])
    metrics: dict[str, float] = {}
    # per column (1-D): as the rows of a row-major (rows, 2) block give them, whatever the layout of ``a``
    err = [a[:, EXCHANGE_COLUMNS.index(f"q{i}d")] - a[:, EXCHANGE_COLUMNS.index(f"q{i}")] for i in (1, 2)]
    ordered = _ordered(t)
    for w in windows or default_windows(t0, t1):
        window = _window(t, w[0], w[1], cp.T, closed=True, ordered=ordered)
        tag = _window_tag(w)
        for i in range(2):
            e = err[i][window]
            metrics[f"q{i + 1}_err_max_{tag}"] = float(np.max(np.abs(e))) if e.size else math.nan
            metrics[f"q{i + 1}_err_rms_{tag}"] = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    by_id = {c.id: c for c in checks}
    metrics["S1_err_settled"], metrics["S2_err_settled"] = (v / 100.0 for v in by_id["AC4"].values)
    pressures = [a[:, EXCHANGE_COLUMNS.index(n)] for n in ("P1a", "P1b", "P2a", "P2b")]
    metrics["P_max"] = float(np.max([p.max() for p in pressures]))
    metrics["P_min"] = float(np.min([p.min() for p in pressures]))
    metrics["n_saturated"] = math.nan if saturated is None else float(saturated)
    metrics["n_nu_clamped"] = math.nan if clamped is None else float(clamped)
    metrics["saturated"] = math.nan if saturated is None else float(saturated > 0)
    ratio = a[-1, EXCHANGE_COLUMNS.index("pihat1") :] / np.asarray(_pi(pi_true))
    metrics["pihat_err_final"] = float(np.max(np.abs(ratio - 1.0)))
    verdicts = []
    for name in ("AC1", "AC2", "AC3", "AC4", "AC5", "AC6", "AC8", "AC9", "AC10"):
        # NaN where `softarm verify` says N/A (the same reasons), or where nothing could be measured
        if by_id[name].applicable and not all(math.isnan(v) for v in by_id[name].values):
            metrics[name] = float(by_id[name].passed)
            verdicts.append(by_id[name].passed)
        else:
            metrics[name] = math.nan
    metrics["AC_all"] = float(all(verdicts))
    return Evaluation(checks, metrics)


def _pi(pi_true: tuple[float, ...] | None) -> tuple[float, ...]:
    from ...controller.parameters import true_pi_new

    return true_pi_new() if pi_true is None else tuple(pi_true)
