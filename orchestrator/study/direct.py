"""Closed loop without FMI: :func:`controller.step.controller_step` and the plant math in the S13 order.

At ``t_k`` the controller computes ``P_k`` from the plant state at ``t_k``; the plant then integrates
``[t_k, t_k+1)`` with RK4 and ``P_k`` held (Gauss-Seidel, no loop delay). ``loop_delay=1`` reproduces a
Jacobi master instead: the plant holds on ``[t_k, t_k+1)`` the controller output computed at
``t_k-1`` (on ``[t_0, t_1)`` the controller's initial output, which equals its sample-0 result), the
set-up of the delay compensation (docs/model.md).

The result is in the exchange format (docs/model.md) (:data:`EXCHANGE_COLUMNS`), plus diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ...controller.parameters import ControllerParameters, StiffnessSchedule
from ...controller.references import reference_at
from ...controller.step import Measurement, controller_step, initial_state
from ...plant.actuator import pair_stiffness
from ...plant.parameters import ArmParameters
from ...plant.simulate import advance

__all__ = [
    "EXCHANGE_COLUMNS",
    "DirectLoopError",
    "DirectResult",
    "constant_stiffness",
    "default_initial_state",
    "run_direct",
    "write_exchange",
    "write_exchange_csv",
]

#: row terminator of exchange.csv (CRLF, as written from the start)
_CSV_NEWLINE = "\r\n"

EXCHANGE_COLUMNS: tuple[str, ...] = (
    "t", "q1", "q2", "q1dot", "q2dot", "q1d", "q2d", "S1", "S2", "Sd1", "Sd2",
    "P1a", "P1b", "P2a", "P2b", *(f"pihat{j}" for j in range(1, 9)),
)  # fmt: skip


class DirectLoopError(ValueError):
    """Invalid arguments of the direct loop."""


@dataclass(frozen=True)
class DirectResult:
    """Result of :func:`run_direct`.

    Attributes
    ----------
    exchange : numpy.ndarray, shape (n + 1, 23)
        Rows ``t_k``, columns :data:`EXCHANGE_COLUMNS` (SI units, pressures in Pa).
    nu : numpy.ndarray, shape (n + 1, 2)
        Null-space coordinates used for the logged pressures [Pa].
    S_hat : numpy.ndarray, shape (n + 1, 2)
        Controller stiffness estimate behind the logged pressures [N m/rad].
    S_meas : numpy.ndarray, shape (n + 1, 2)
        Stiffness fed back to the controller at ``t_k`` (true S at ``q_k`` with the previous
        interval's pressures; 0 at k = 0) [N m/rad].
    n_nu_clamped, n_saturated : int
        Controller counters at the end of the run.
    """

    exchange: np.ndarray
    nu: np.ndarray
    S_hat: np.ndarray
    S_meas: np.ndarray
    n_nu_clamped: int
    n_saturated: int

    def column(self, name: str) -> np.ndarray:
        """One exchange column by name (a view)."""
        return self.exchange[:, EXCHANGE_COLUMNS.index(name)]


def default_initial_state(params: ControllerParameters) -> tuple[float, float, float, float]:
    """``x(0) = (q_d(0), qdot_d(0))`` of the built-in references (S8.3: the arm starts on the trajectory)."""
    (q1, q2), (v1, v2), _, _ = reference_at(params, 0)
    return (q1, q2, v1, v2)


def constant_stiffness(params: ControllerParameters) -> ControllerParameters:
    """Run-B variant of S9: the same parameters with ``S_d`` held at its initial value (no steps)."""
    return replace(
        params,
        S_ref1=StiffnessSchedule(params.S_ref1.initial),
        S_ref2=StiffnessSchedule(params.S_ref2.initial),
    )


def run_direct(
    controller: ControllerParameters | None = None,
    arm: ArmParameters | None = None,
    t_end: float = 40.0,
    x0: tuple[float, float, float, float] | None = None,
    loop_delay: int = 0,
    substeps: int = 1,
) -> DirectResult:
    """Simulate the closed loop controller + plant without FMI.

    Parameters
    ----------
    controller : ControllerParameters, optional
        Controller parameters (default: the values of docs/model.md); its ``T`` is the communication step.
    arm : ArmParameters, optional
        Plant parameters (default: the values of docs/model.md).
    t_end : float
        End time [s]; ``n = round(t_end / T)`` intervals, ``n + 1`` logged samples.
    x0 : (float, float, float, float), optional
        Initial plant state ``(q1, q2, q1dot, q2dot)`` [rad, rad/s]; default on the reference.
    loop_delay : {0, 1}
        0: Gauss-Seidel order of S13. 1: one-sample delay of a Jacobi master (S10.1a).
    substeps : int
        RK4 steps per interval (>= 1).

    Returns
    -------
    DirectResult

    Raises
    ------
    DirectLoopError
        Invalid ``t_end``, ``loop_delay`` or ``substeps``.
    """
    cp = ControllerParameters() if controller is None else controller
    ap = ArmParameters() if arm is None else arm
    if loop_delay not in (0, 1):
        raise DirectLoopError(f"loop_delay={loop_delay!r} is invalid: must be 0 or 1")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise DirectLoopError(f"substeps={substeps!r} is invalid: must be an integer >= 1")
    if not (math.isfinite(t_end) and t_end > 0.0):
        raise DirectLoopError(f"t_end={t_end!r} is invalid: must be finite and > 0 s")
    T = cp.T
    n = round(t_end / T)
    m1, m2 = ap.joint1, ap.joint2
    x = np.array(default_initial_state(cp) if x0 is None else x0, dtype=float)
    zero2 = (0.0, 0.0)

    out = np.empty((n + 1, len(EXCHANGE_COLUMNS)))
    nu = np.empty((n + 1, 2))
    s_hat = np.empty((n + 1, 2))
    s_meas = np.empty((n + 1, 2))
    state = initial_state(cp)
    held = None  # (pressures, diagnostics) the plant holds on the current interval (delayed loop)
    p_last = None  # pressures held on the previous interval
    for k in range(n + 1):
        q1, q2, v1, v2 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        if p_last is None:
            sm1 = sm2 = 0.0
        else:
            sm1 = pair_stiffness(q1, p_last[0], p_last[1], m1)
            sm2 = pair_stiffness(q2, p_last[2], p_last[3], m2)
        meas = Measurement(q1, q2, v1, v2, sm1, sm2)
        if loop_delay and held is None:
            held = controller_step(state, meas, None, cp)[:2]  # initial output (state not advanced)
        P, diag, state = controller_step(state, meas, None, cp)
        if loop_delay:
            (P, diag), held = held, (P, diag)
        (qd1, qd2), _, _, (sd1, sd2) = reference_at(cp, k)
        s1 = pair_stiffness(q1, P[0], P[1], m1)  # S_k: true stiffness at q_k with P_k (S10.2)
        s2 = pair_stiffness(q2, P[2], P[3], m2)
        out[k, :11] = (cp.t_start + k * T, q1, q2, v1, v2, qd1, qd2, s1, s2, sd1, sd2)
        out[k, 11:15] = P
        out[k, 15:] = diag.pihat
        nu[k] = diag.nu
        s_hat[k] = diag.S_hat
        s_meas[k] = (sm1, sm2)
        if k < n:
            x = advance(x, P, zero2, T, T / substeps, ap)
        p_last = P
    return DirectResult(out, nu, s_hat, s_meas, state.n_nu_clamped, state.n_saturated)


def _checked_exchange(exchange: np.ndarray) -> np.ndarray:
    data = np.asarray(exchange, dtype=float)
    if data.ndim != 2 or data.shape[1] != len(EXCHANGE_COLUMNS):
        raise DirectLoopError(
            f"exchange array has shape {data.shape}, expected (rows, {len(EXCHANGE_COLUMNS)})"
        )
    return data


def write_exchange(path: str | Path, exchange: np.ndarray, csv: bool = False) -> list[Path]:
    """Write exchange-format rows (docs/model.md: the exchange format) as a binary columnar file
    (``exchange.npz``, :func:`orchestrator.results.write_columns`: every float64 as it is, each distinct
    column once), and with ``csv`` as CSV text beside it (``exchange.csv``, the text of
    :func:`write_exchange_csv`, without a binary copy: the ``.npz`` is the table itself).

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file.
    exchange : numpy.ndarray, shape (m, 23)
        Rows in :data:`EXCHANGE_COLUMNS` order.
    csv : bool
        Also write the CSV text (same stem, suffix ``.csv``).

    Returns
    -------
    list of Path
        The files written: the ``.npz``, then the CSV.

    Raises
    ------
    DirectLoopError
        Wrong number of columns.
    """
    from ..results import write_columns, write_csv_table

    data = _checked_exchange(exchange)
    out = [write_columns(path, EXCHANGE_COLUMNS, data)]
    if csv:
        text = Path(path).with_suffix(".csv")
        write_csv_table(text, EXCHANGE_COLUMNS, data, newline=_CSV_NEWLINE)
        out.append(text)
    return out


def write_exchange_csv(path: str | Path, exchange: np.ndarray) -> Path:
    """Write exchange-format rows to CSV (docs/model.md: the exchange format): header row, one row per
    ``t_k``.

    Values are written in their shortest text that reads back as the same float64 (``0.1``, ``0``,
    ``-0``, ``1e+300``; :func:`orchestrator.results.format_blocks`), CRLF row ends, the header names
    unquoted. A binary copy, ``<stem>.npz``, is written beside it for fast reading
    (:func:`orchestrator.results.write_binary_copy`).

    Parameters
    ----------
    path : str or Path
        Output file.
    exchange : numpy.ndarray, shape (m, 23)
        Rows in :data:`EXCHANGE_COLUMNS` order.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    DirectLoopError
        Wrong number of columns.
    """
    data = _checked_exchange(exchange)
    from ..results import write_binary_copy, write_csv_table

    out = Path(path)
    digest = write_csv_table(out, EXCHANGE_COLUMNS, data, newline=_CSV_NEWLINE, sha256=True)
    write_binary_copy(out, data, str(digest))
    return out
