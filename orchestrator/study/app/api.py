"""The Python API of softarm: build the FMUs, run the study, sweep, check an FMU, list what can be set.

Every ``softarm`` command is a thin layer over these functions (one code path). The names of
:data:`__all__` are re-exported by :mod:`softarm` itself (``softarm.run(...)``), imported on first use so
that ``import softarm`` stays fast.

Example
-------
>>> import softarm
>>> study = softarm.run("default", set={"experiment.stop": 2.0})  # doctest: +SKIP
>>> study.table["plant.q1"]                                         # doctest: +SKIP
>>> [check.verdict for check in study.verify()]                     # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from ...errors import OrchestratorError
from ...stopping import Interrupted, StopToken, deferred_interrupt

if TYPE_CHECKING:  # imported where used: `import softarm` and `softarm --help` start without them
    import pandas as pd
    from matplotlib.figure import Figure

    from ...linearize import Linearization
    from ...results import Results
    from ...runner import StudyOutcome
    from ...snapshot import Snapshot
    from ...system import System
    from ..acceptance import CheckResult
    from ..contract import CheckReport
    from ..crosscheck import CrossCheckFolder
    from ..sweep.runner import SweepOutcome

__all__ = [
    "FMU_ROLES",
    "MAIN_RUN",
    "ApiError",
    "Interrupted",
    "RunFailedError",
    "RunResult",
    "StopToken",
    "StudyResult",
    "build",
    "check",
    "cross_check",
    "fmu_builds",
    "fmu_path",
    "linearize",
    "load",
    "parameters",
    "run",
    "scenarios",
    "sweep",
]

#: the FMUs ``softarm build`` writes, by role: the model name (file ``<name>.fmu``)
FMU_ROLES: dict[str, str] = {
    "plant": "SoftArmPlant",
    "controller": "SoftArmController",
    "pulse": "TorquePulse",
}
#: the key of the main run in :attr:`StudyResult.runs` (its companion run is under its sub-folder's name)
MAIN_RUN = "main"
#: the plant's states, pressure inputs and external torques, in the order a sequence of them gives them
PLANT_STATES = ("q1", "q2", "q1dot", "q2dot")
PLANT_PRESSURES = ("P1a", "P1b", "P2a", "P2b")
PLANT_TORQUES = ("tau_ext1", "tau_ext2")
#: the marker of a shipped scenario's one-line description (``softarm scenarios``)
DESCRIPTION_MARK = "# description:"

Overrides = Mapping[str, Any] | Sequence[str] | None


class ApiError(OrchestratorError, ValueError):
    """A bad argument to a softarm API function; the message names it and what is allowed."""


class RunFailedError(OrchestratorError):
    """A run failed; :attr:`result` holds what it recorded (a :class:`StudyResult`, or None when nothing
    was recorded). A run that was stopped raises :class:`Interrupted` instead."""

    def __init__(self, message: str, result: StudyResult | None = None) -> None:
        super().__init__(message)
        self.result = result


# --------------------------------------------------------------------------------- FMUs
def build(
    out: str | Path | None = None, *, native: bool = False, platforms: tuple[str, ...] | None = None
) -> dict[str, Path]:
    """Build SoftArmPlant.fmu, SoftArmController.fmu and TorquePulse.fmu.

    Parameters
    ----------
    out : str or Path, optional
        Destination folder; default :func:`softarm.fmus.build.default_fmu_dir` (``$SOFTARM_FMU_DIR``,
        ``fmus/`` of a checkout, else a per-version folder in the user's cache). Commands and the API
        look for the FMUs there, so a build elsewhere needs ``SOFTARM_FMU_DIR`` to be found.
    native : bool
        Build the native FMUs instead (the same models in C, no Python: ``SoftArmPlantNative.fmu``, ...,
        and beside them their FMI 3.0 versions ``SoftArmPlantNative3.fmu`` ...; needs a C compiler, else
        :class:`softarm.fmus.build.BuildError` and nothing is built).
    platforms : tuple of str, optional
        With ``native``: the platforms to build a binary for (``"linux64"``, ``"win64"``,
        ``"aarch64-linux"``; default: all). One whose compiler is missing is skipped, with a line on
        stderr; an unknown name raises :class:`softarm.fmus.platforms.UnknownPlatformError`.

    Returns
    -------
    dict of str to Path
        The FMU files by role (``"plant"``, ``"controller"``, ``"pulse"``); with ``native``, the FMI 2.0
        ones.
    """
    from ....fmus.build import build_all, default_fmu_dir
    from ....fmus.native_build import build_native

    dest = Path(out) if out is not None else default_fmu_dir()
    if platforms is not None and not native:
        raise ApiError(
            f"platforms={platforms!r}: only the native FMUs are built per platform (pass native=True)"
        )
    paths = build_native(dest, platforms=platforms) if native else build_all(dest)
    by_name = {path.stem.removesuffix("Native"): path for path in paths}
    return {role: by_name[name] for role, name in FMU_ROLES.items()}


def fmu_path(role: str) -> Path:
    """The FMU file of ``role`` where ``softarm build`` puts it and every command looks for it.

    Parameters
    ----------
    role : str
        ``"plant"``, ``"controller"`` or ``"pulse"``.

    Returns
    -------
    Path
        The file (it exists only after :func:`build`, or the first run, which builds what is missing).

    Raises
    ------
    ApiError
        An unknown role.
    """
    from ....fmus.build import default_fmu_dir

    if role not in FMU_ROLES:
        raise ApiError(f"role {role!r}: give one of {', '.join(map(repr, FMU_ROLES))}")
    return default_fmu_dir() / f"{FMU_ROLES[role]}.fmu"


def fmu_builds() -> dict[str, dict[str, str]]:
    """The build identity of each FMU present where :func:`fmu_path` looks (``softarm --version``).

    Returns
    -------
    dict of str to dict
        By role, for each FMU file that exists: ``path``, ``guid`` and ``bundle`` (the package name its
        code is bundled under in ``resources/``, ``softarm_fmu_<hash of the code>``; "" if none).
        Read from the archive alone (no FMI library, nothing loaded).
    """
    import zipfile

    from ....fmus.build import BUNDLE_PREFIX
    from ...errors import FMULoadError
    from ...interface import fmu_interface

    found: dict[str, dict[str, str]] = {}
    for role in FMU_ROLES:
        path = fmu_path(role)
        if not path.is_file():
            continue
        try:
            guid = fmu_interface(path).guid
            with zipfile.ZipFile(path) as archive:
                prefix = f"resources/{BUNDLE_PREFIX}"
                bundles = {
                    n[len("resources/") :].split("/")[0] for n in archive.namelist() if n.startswith(prefix)
                }
        except (FMULoadError, OSError, zipfile.BadZipFile) as exc:
            found[role] = {"path": str(path), "guid": "", "bundle": "", "error": f"unreadable: {exc}"}
            continue
        packages = sorted(b for b in bundles if not b.endswith(".py"))
        found[role] = {"path": str(path), "guid": guid, "bundle": packages[0] if packages else ""}
    return found


def check(fmu: str | Path, role: str, rename: Mapping[str, str] | None = None) -> CheckReport:
    """Check a candidate FMU against the SoftArm contract of ``role`` (what ``softarm check`` prints).

    Parameters
    ----------
    fmu : str or Path
        The FMU file.
    role : str
        ``"plant"`` or ``"controller"``.
    rename : dict of str to str, optional
        The FMU's name of a contract variable, by contract name.

    Returns
    -------
    softarm.orchestrator.study.contract.CheckReport
        ``ok``, and the ``errors``, ``warnings`` and ``notes`` found (one sentence each).

    Raises
    ------
    ApiError
        A role other than ``"plant"`` or ``"controller"``.
    """
    from ..contract import ROLES, check_fmu

    if role not in ROLES:
        raise ApiError(f"role {role!r}: give one of {', '.join(map(repr, ROLES))}")
    return check_fmu(Path(fmu), role, dict(rename) if rename else None)


def cross_check(
    out: str | Path, *, fmu_dir: str | Path | None = None, stop: float | None = None
) -> CrossCheckFolder:
    """Write the native FMUs as an FMI cross-check vendor folder (what ``softarm cross-check OUT`` writes).

    Per FMI version (2.0, 3.0), type (``cs``; ``me`` for the plant) and platform whose binary the FMUs
    carry: the FMU, its reference result (the default study's closed loop, a short run), its options and
    input signals; and, for this machine's platform, FMPy's import of each FMU alone (``passed`` or
    ``failed``). ``python -m fmpy.cross_check.validate_vendor_repo OUT`` checks it.

    Parameters
    ----------
    out : str or Path
        A new (or empty) folder.
    fmu_dir : str or Path, optional
        Where the native FMUs are, built there first when missing or stale; default
        :func:`softarm.fmus.build.default_fmu_dir`.
    stop : float, optional
        Length of the closed loop of the references [s], at most (and by default)
        :data:`softarm.orchestrator.study.crosscheck.STOP` (2 s: the files stay within the layout's 1 MB).

    Returns
    -------
    softarm.orchestrator.study.crosscheck.CrossCheckFolder
        The folder, its entries (``result``: ``"passed"``, ``"failed"`` or None where not run here).

    Raises
    ------
    softarm.orchestrator.study.crosscheck.CrossCheckError
        ``out`` is not empty, ``stop`` is out of range or a file breaks the layout's limits.
    """
    from ..crosscheck import STOP, write_cross_check

    return write_cross_check(
        Path(out), None if fmu_dir is None else Path(fmu_dir), stop=STOP if stop is None else stop
    )


# --------------------------------------------------------------------------------- linearisation
Point = Sequence[float] | Mapping[str, float] | None


def linearize(
    state: Point = None,
    pressures: Point = None,
    *,
    tau_ext: Point = None,
    run: StudyResult | RunResult | str | Path | None = None,
    time: float | None = None,
    set: Mapping[str, Any] | None = None,  # the name of `run(set=...)`
    fmu: str | Path | None = None,
    instance: str = "plant",
) -> Linearization:
    """The plant's linear model (A, B, C, D and the eigenvalues of A) at an operating point, from the
    FMU's exact directional derivatives (``softarm linearize``).

    States x = (q1, q2, q1dot, q2dot), inputs u = (P1a, P1b, P2a, P2b, tau_ext1, tau_ext2), outputs
    y = (q1, q2, q1dot, q2dot, S1, S2, tau1, tau2) for the native plant; A = d der(x)/dx,
    B = d der(x)/du, C = dy/dx, D = dy/du.

    Parameters
    ----------
    state : sequence of 4 floats or dict, optional
        (q1, q2, q1dot, q2dot) [rad, rad, rad/s, rad/s], or some of them by name; default: the FMU's
        initial state (``q1_0`` ... ``q2dot_0``: the initial posture at rest).
    pressures : sequence of 4 floats or dict, optional
        (P1a, P1b, P2a, P2b) [Pa], or some by name; default: the FMU's start values (the pressures that
        hold the initial posture at rest, stiffness 5 and 3 N.m/rad).
    tau_ext : sequence of 2 floats or dict, optional
        (tau_ext1, tau_ext2) [N.m]; default 0.
    run : StudyResult, RunResult, str or Path, optional
        Instead of ``state`` and ``pressures``: a run (the main run of a :class:`StudyResult`) or a
        result folder (:func:`load`); the point is the plant's recorded state, pressures and external
        torques at ``time``, with the run's plant parameters.
    time : float, optional
        With ``run``: the time of the run [s]; the recorded row nearest to it is taken (its time is in
        the result's :attr:`~softarm.orchestrator.linearize.Linearization.point`).
    set : dict, optional
        Plant parameters, by name (``{"m2": 1.0}``; ``"plant.m2"`` as :func:`parameters` lists them
        is the same), over the run's when ``run`` is given.
    fmu : str or Path, optional
        An FMI 2.0 FMU with Model Exchange and directional derivatives; default: the native plant
        ``SoftArmPlantNative.fmu`` where :func:`build` puts it (built first when missing or stale).
    instance : str
        The plant's instance name in ``run``.

    Returns
    -------
    softarm.orchestrator.linearize.Linearization
        ``A``, ``B``, ``C``, ``D``, the names and units, ``eigenvalues``, the operating point; ``print``
        shows it all, ``to_dict()`` gives it as JSON data.

    Raises
    ------
    ApiError
        ``run`` without ``time`` or the other way round, both a run and a state or pressures, a
        sequence of the wrong length, a time outside the run, a run without the plant's columns.
    softarm.orchestrator.errors.LinearizationError
        The FMU has no Model Exchange or no directional derivatives, a name it does not have, a value
        that is not finite, or the FMU refused the point (e.g. a joint outside its range).
    """
    from ...linearize import linearize as linearize_fmu
    from ..native import native_plant

    parameters = _plant_parameters(set, instance)
    label, point_time = "", 0.0
    if run is not None or time is not None:
        if run is None:
            raise ApiError(
                "time= is a time of a run: give run= too (a StudyResult, RunResult or result folder)"
            )
        if time is None:
            raise ApiError("run= needs time=: the time of the run whose state and pressures are taken [s]")
        if state is not None or pressures is not None or tau_ext is not None:
            raise ApiError(
                "give the operating point either as state and pressures or as run= and time=, not both"
            )
        recorded = _run_point(run, time, instance)
        state, pressures, tau_ext = recorded.state, recorded.pressures, recorded.tau_ext
        parameters = {**recorded.parameters, **parameters}
        label, point_time = recorded.label, recorded.time
    given_states = _by_name(state, PLANT_STATES, "state")
    inputs = {
        **_by_name(pressures, PLANT_PRESSURES, "pressures"),
        **_by_name(tau_ext, PLANT_TORQUES, "tau_ext"),
    }
    path = Path(fmu) if fmu is not None else native_plant()
    return linearize_fmu(path, given_states or None, inputs or None, parameters, time=point_time, label=label)


def _plant_parameters(given: Mapping[str, Any] | None, instance: str) -> dict[str, Any]:
    """``set=`` of :func:`linearize` by parameter name (an ``instance.`` prefix taken off)."""
    if given is None:
        return {}
    if not isinstance(given, Mapping):
        raise ApiError(f"set={given!r}: give a dict of plant parameters, e.g. {{'m2': 1.0}}")
    prefix = f"{instance}."
    return {str(k).removeprefix(prefix): v for k, v in given.items()}


def _by_name(given: Point, names: Sequence[str], what: str) -> dict[str, float]:
    """``state``, ``pressures`` or ``tau_ext`` of :func:`linearize` by name (a sequence: in the order
    of ``names``)."""
    if given is None:
        return {}
    if isinstance(given, Mapping):
        return dict(given)
    try:
        if isinstance(given, str | bytes):
            raise TypeError(given)
        values = list(given)  # a list, a tuple, a numpy array
    except TypeError:
        raise ApiError(
            f"{what}={given!r}: give {len(names)} numbers ({', '.join(names)}) or a dict by name"
        ) from None
    if len(values) != len(names):
        raise ApiError(f"{what}: {len(values)} value(s) given, {len(names)} expected ({', '.join(names)})")
    return dict(zip(names, values, strict=True))


@dataclass(frozen=True)
class _RunPoint:
    """The plant's recorded values in one row of a run (:func:`_run_point`)."""

    state: dict[str, float]
    pressures: dict[str, float]
    tau_ext: dict[str, float]
    parameters: dict[str, Any]
    time: float
    label: str


def _run_point(run: StudyResult | RunResult | str | Path, time: float, instance: str) -> _RunPoint:
    """The plant's state, pressures and external torques in the row of ``run`` nearest to ``time``."""
    import numpy as np

    if isinstance(run, str | Path):
        study = load(run)
        chosen, where = study.main, f"the run in {study.directory}"
    elif isinstance(run, StudyResult):
        chosen = run.main
        where = f"the run in {run.directory}" if run.directory is not None else f"the run of {chosen.label!r}"
    elif isinstance(run, RunResult):
        chosen, where = run, f"the run of {run.label!r}"
    else:
        raise ApiError(f"run={run!r}: give a StudyResult, a RunResult or a result folder")
    if isinstance(time, bool) or not isinstance(time, int | float) or not np.isfinite(time):
        raise ApiError(f"time={time!r}: give a finite number of seconds")
    table = chosen.table
    wanted = [f"{instance}.{n}" for n in (*PLANT_STATES, *PLANT_PRESSURES)]
    missing = [c for c in ["time", *wanted] if c not in table.columns]
    if missing or table.empty:
        said = f"lacks the columns {', '.join(missing)}" if missing else "has no rows"
        raise ApiError(
            f"{where} {said}: it must record the plant's state and pressures (instance {instance!r})"
        )
    times = table["time"].to_numpy(dtype=float)
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    if not times[0] - step / 2 <= time <= times[-1] + step / 2:
        raise ApiError(f"time={time:g} s is outside {where}: t = {times[0]:g} ... {times[-1]:g} s")
    row = int(np.argmin(np.abs(times - time)))
    values = table.iloc[row]

    def named(names: Sequence[str]) -> dict[str, float]:
        return {n: float(values[f"{instance}.{n}"]) for n in names if f"{instance}.{n}" in table.columns}

    component = next((c for c in chosen.system.components if c.name == instance), None)
    recorded = dict(component.parameters) if component is not None else {}
    at = float(times[row])
    return _RunPoint(
        named(PLANT_STATES),
        named(PLANT_PRESSURES),
        named(PLANT_TORQUES),
        recorded,
        at,
        f"{where} at t = {at:.9g} s",
    )


# --------------------------------------------------------------------------------- scenarios
def scenarios() -> dict[str, str]:
    """The shipped scenarios (``softarm run NAME``) with their one-line descriptions.

    Returns
    -------
    dict of str to str
        Scenario name -> description (the ``# description:`` line of its TOML file).
    """
    from ..runs import SCENARIO_DIR, scenario_names

    found: dict[str, str] = {}
    for name in scenario_names():
        text = (SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8")
        lines = [ln for ln in text.splitlines() if ln.startswith(DESCRIPTION_MARK)]
        found[name] = lines[0][len(DESCRIPTION_MARK) :].strip() if lines else ""
    return found


def parameters(scenario: str | Path = "default") -> pd.DataFrame:
    """Every parameter a ``--set`` (or ``set=``) may change in ``scenario``, read from its FMUs.

    Parameters
    ----------
    scenario : str or Path
        A shipped scenario name or a ``.toml`` system description (its FMUs are built if missing).

    Returns
    -------
    pandas.DataFrame
        One row per ``instance.parameter`` (then ``experiment.start``, ``stop``, ``step``), indexed by
        that name, with columns ``type``, ``value`` (the scenario's value, else the FMU's start value),
        ``default`` (the FMU's start value), ``unit``, ``min``, ``max`` (None where the FMU declares
        none), ``variability`` and ``description``.
    """
    import pandas as pd

    from ...interface import POSITIVE_MIN, fmu_interface, typed_start

    system, _ = _prepare(str(scenario), [], None, None)
    rows = []
    for comp in system.components:
        if comp.fmu is None:
            continue
        interface = fmu_interface(comp.fmu)
        back = {fmu_name: contract for contract, fmu_name in comp.rename.items()}
        for v in interface.variables.values():
            if v.causality != "parameter":
                continue
            name = back.get(v.name, v.name)
            default = typed_start(v.start, v.type)
            unit = v.unit or interface.declared(v, "unit")
            low, high = interface.declared_range(v)
            rows.append(
                {
                    "name": f"{comp.name}.{name}",
                    "type": v.type,
                    "value": comp.parameters.get(name, default),
                    "default": default,
                    "unit": unit,
                    "min": low,
                    "max": high,
                    "variability": v.variability,
                    "description": v.description,
                }
            )
    # as the system description's check has them: any start, a stop after it, a step > 0
    experiment = (
        ("start", None, "the experiment's start time"),
        ("stop", None, "the experiment's stop time (after its start)"),
        ("step", POSITIVE_MIN, "communication step"),
    )
    for key, low, description in experiment:
        value = float(getattr(system.experiment, key))
        rows.append(
            {
                "name": f"experiment.{key}",
                "type": "Real",
                "value": value,
                "default": value,
                "unit": "s",
                "min": low,
                "max": None,
                "variability": "fixed",
                "description": description,
            }
        )
    return pd.DataFrame(rows).set_index("name")


# --------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class RunResult:
    """One run of a study.

    Attributes
    ----------
    name : str
        :data:`MAIN_RUN` or the companion's sub-folder (``"constant-stiffness"``, ``"no-pulse"``).
    label : str
        The scenario's label.
    table : pandas.DataFrame
        Every recorded row: ``time`` [s] then every ``instance.variable``.
    units : dict of str to str or None
        Unit of each column of ``table`` (None: not declared); also ``table.attrs["units"]``.
    exchange : pandas.DataFrame or None
        The exchange table (columns ``t``, ``q1``, ..., ``pihat8``; SI units), None for a system
        without plant and controller.
    metadata : dict
        Provenance: scenario, FMU hashes and GUIDs, experiment, status, timing, versions
        (``metadata.json`` of a result folder).
    system : softarm.orchestrator.system.System
        The system that ran.
    snapshots : tuple of softarm.orchestrator.snapshot.Snapshot
        The snapshots the run took (``snapshot_at``), in time order; each has ``time`` [s] and
        ``path`` (its file in the result folder; None for a run in memory, ``write(path)`` saves it).
    """

    name: str
    label: str
    table: pd.DataFrame
    units: Mapping[str, str | None]
    exchange: pd.DataFrame | None
    metadata: Mapping[str, Any]
    system: System = field(repr=False)
    snapshots: tuple[Snapshot, ...] = field(default=(), repr=False)

    @property
    def status(self) -> str:
        """``"ok"``, ``"error"`` or ``"interrupted"``."""
        return str(self.metadata.get("status"))

    def counters(self) -> dict[str, int]:
        """The controller's ``n_nu_clamped`` and ``n_saturated`` at the end (empty: not recorded)."""
        names = {"controller.n_nu_clamped": "n_nu_clamped", "controller.n_saturated": "n_saturated"}
        if not set(names) <= set(self.table.columns) or self.table.empty:
            return {}
        last = self.table.iloc[-1]
        return {key: int(last[name]) for name, key in names.items()}


@dataclass(frozen=True, eq=False)
class StudyResult:
    """The runs of :func:`run` (a main run and its companion) or of a result folder (:func:`load`).

    Attributes
    ----------
    runs : dict of str to RunResult
        :data:`MAIN_RUN` first, then the companion run under its sub-folder's name.
    directory : Path or None
        The result folder (None: nothing was written).
    """

    runs: Mapping[str, RunResult]
    directory: Path | None = None

    @property
    def main(self) -> RunResult:
        """The main run (run A of the default study)."""
        return self.runs[MAIN_RUN]

    @property
    def table(self) -> pd.DataFrame:
        """The main run's recorded table (``time`` then every ``instance.variable``)."""
        return self.main.table

    @property
    def snapshots(self) -> tuple[Snapshot, ...]:
        """The main run's snapshots (:attr:`RunResult.snapshots`)."""
        return self.main.snapshots

    @property
    def units(self) -> Mapping[str, str | None]:
        """Units of the main run's columns."""
        return self.main.units

    @property
    def exchange(self) -> pd.DataFrame | None:
        """The main run's exchange table."""
        return self.main.exchange

    @property
    def metadata(self) -> Mapping[str, Any]:
        """The main run's metadata."""
        return self.main.metadata

    def verify(self) -> list[CheckResult]:
        """AC1-AC10 of the main run, as ``softarm verify`` computes them.

        Returns
        -------
        CheckResults
            A list of :class:`~softarm.orchestrator.study.acceptance.CheckResult` that prints as a table.
            Per check: ``id``, ``values``, ``threshold``, ``verdict`` (PASS, FAIL, N/A), ``passed`` in
            three states (True, False, None: N/A), ``failed`` and ``not_applicable`` (why it cannot
            apply: a run shorter than 40 s, no stiffness step, no run B).

        A main run that did not finish (failed, interrupted) is judged N/A by every check, which says
        why (the checks judge complete runs); the values are those of the rows it recorded.

        Raises
        ------
        softarm.orchestrator.study.runs.StudyError
            The main run has no exchange table (no plant and controller), or did not finish before
            recording two rows.
        """
        from ..acceptance import CheckResults
        from ..runs import COMPANION_DIR, StudyError, verify, verify_tables

        if self.directory is not None:
            return verify(self.directory)
        if self.exchange is None and self.main.status == "ok":
            raise StudyError("the run has no exchange table (a system without plant and controller)")
        twin = self.runs.get(COMPANION_DIR)
        run_b = twin.exchange.to_numpy() if twin is not None and twin.exchange is not None else None
        if self.main.status == "ok":
            return verify_tables(self.exchange.to_numpy(), run_b, self.main.system, self.main.counters())
        # a run that did not finish: the checks judge whole runs; each says why it does not apply
        error = self.main.metadata.get("error") or {}
        at = f" at t = {error['time']:g} s" if isinstance(error.get("time"), int | float) else ""
        reason = f"the run did not finish ({self.main.status}{at}): the checks judge complete runs"
        if self.exchange is None or len(self.exchange) < 2:
            raise StudyError(f"{reason}; it recorded no exchange rows to judge")
        checks = verify_tables(self.exchange.to_numpy(), run_b, self.main.system, {})
        return CheckResults(dataclasses.replace(c, not_applicable=reason) for c in checks)

    def plot(self) -> dict[str, Figure]:
        """Figs 4-7 of the main run, and the comparison with its companion when there is one.

        Returns
        -------
        dict of str to matplotlib.figure.Figure
            By the file name ``softarm run`` gives the figure (``fig4_positions.png``, ...). Nothing is
            written; ``figure.savefig(path)`` writes one.
        """
        from ....controller.parameters import true_pi_new
        from ..figures import all_figures
        from ..runs import COMPANIONS, StudyError

        if self.exchange is None:
            raise StudyError("the run has no exchange table to plot (a system without plant and controller)")
        columns = _columns(self.exchange)
        companion = COMPANIONS.get(self.main.label)
        twin = self.runs.get(companion.directory) if companion is not None else None
        if twin is not None and twin.exchange is not None:
            return all_figures(
                columns, pi_true=true_pi_new(), run_b=_columns(twin.exchange), comparison=companion.figure
            )
        return all_figures(columns, pi_true=true_pi_new())

    def __str__(self) -> str:
        lines = []
        where = f" in {self.directory}" if self.directory is not None else " (nothing written)"
        lines.append(f"softarm study of {self.main.label!r}{where}")
        for key, r in self.runs.items():
            t = r.table["time"] if "time" in r.table else None
            span = f"t = {t.iloc[0]:g} ... {t.iloc[-1]:g} s" if t is not None and len(t) else "no rows"
            size = f"{len(r.table)} rows x {len(r.table.columns)} columns"
            lines.append(f"  {key}: {r.label}, {r.status}, {size}, {span}")
        if self.exchange is not None:
            try:
                checks = self.verify()
            except OrchestratorError as exc:
                lines.append(f"  checks: not computed ({exc})")
            else:
                from ..acceptance import summary_line

                lines.append("  checks: " + " ".join(f"{c.id} {c.verdict}" for c in checks))
                lines.append(f"  {summary_line(checks)}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        runs = ", ".join(f"{k}: {len(r.table)} rows" for k, r in self.runs.items())
        return f"<StudyResult {self.main.label!r} ({runs}) directory={self.directory}>"


def _columns(exchange: pd.DataFrame) -> dict[str, Any]:
    return {name: exchange[name].to_numpy() for name in exchange.columns}


def _frame(results: Results) -> tuple[pd.DataFrame, dict[str, str | None]]:
    import pandas as pd

    table = pd.DataFrame(results.data, columns=list(results.columns))
    units = dict(zip(results.columns, results.units, strict=True))
    table.attrs["units"] = units
    return table, units


def _exchange_frame(exchange: Any) -> pd.DataFrame | None:
    import pandas as pd

    from ..direct import EXCHANGE_COLUMNS

    return None if exchange is None else pd.DataFrame(exchange, columns=list(EXCHANGE_COLUMNS))


def load(directory: str | Path) -> StudyResult:
    """The result folder of a finished ``softarm run`` (or ``softarm.run(..., out=DIR)``).

    Parameters
    ----------
    directory : str or Path
        The folder (``--out``); its companion run is read from its sub-folder when there is one.

    Raises
    ------
    softarm.orchestrator.outdir.OutputFolderError
        The folder is not a complete run (partial, still running, failed).
    softarm.orchestrator.study.runs.StudyError
        It holds no softarm run.
    """
    from ...outdir import require_complete
    from ..runs import StudyError, companion_of, exchange_file, read_metadata

    directory = Path(os.path.abspath(directory))
    require_complete(directory)
    if read_metadata(directory) is None:
        raise StudyError(f"{directory} holds no softarm run (no metadata.json)")
    runs = {MAIN_RUN: _load_run(directory, MAIN_RUN)}
    companion = companion_of(directory)
    if companion is not None and exchange_file(directory / companion.directory) is not None:
        runs[companion.directory] = _load_run(directory / companion.directory, companion.directory)
    return StudyResult(runs, directory)


def _load_run(directory: Path, name: str) -> RunResult:
    from ...results import read_results
    from ...system import system_from_dict
    from ..runs import exchange_file, load_exchange_of, read_metadata

    meta = read_metadata(directory) or {}
    table, units = _frame(read_results(directory))
    exchange = load_exchange_of(directory) if exchange_file(directory) is not None else None
    system = system_from_dict(meta["system"])
    snapshots = _read_snapshots(directory)
    return RunResult(
        name, str(meta.get("scenario")), table, units, _exchange_frame(exchange), meta, system, snapshots
    )


def _read_snapshots(directory: Path) -> tuple[Snapshot, ...]:
    """The snapshots in a run's folder, in time order."""
    from ...snapshot import SNAPSHOT_PATTERN, read_snapshot

    return tuple(sorted((read_snapshot(p) for p in directory.glob(SNAPSHOT_PATTERN)), key=lambda s: s.time))


def snapshot_times(value: float | Sequence[float] | str | None) -> tuple[float, ...]:
    """``snapshot_at=`` (a time, a sequence of times, or ``"T,T,..."`` as ``--snapshot-at`` takes it) as
    a tuple of times [s].

    Raises
    ------
    ApiError
        A value that is not a number of seconds.
    """
    if value is None:
        return ()
    items: list[Any]
    if isinstance(value, str):
        items = [v.strip() for v in value.split(",") if v.strip()]
    elif isinstance(value, numbers.Real):
        items = [value]
    else:
        items = list(value)
    times = []
    for item in items:
        try:
            if _is_bool(item):
                raise ValueError(item)
            times.append(float(item))
        except (TypeError, ValueError):
            raise ApiError(f"snapshot_at: {item!r} is not a time in seconds") from None
    return tuple(times)


def _continued(
    snapshot: Snapshot,
    scenario: str | None,
    overrides: Sequence[str],
    plant: Path | None,
    controller: Path | None,
    ssp_dir: Path | None,
    ssp_allow_outside: bool,
    native: bool,
) -> tuple[list[tuple[System, str, str]], dict[str, dict[str, Any]]]:
    """The run that goes on from ``snapshot``: its own system with ``overrides``, or (a scenario, FMUs or
    ``native`` given) that system, checked against the snapshot
    (:func:`softarm.orchestrator.snapshot.check_snapshot`); and the held inputs that ``overrides`` set
    (after the state is restored, :func:`~softarm.orchestrator.snapshot.held_input_overrides`)."""
    from ...snapshot import check_snapshot, held_input_overrides
    from ...system import override_data, system_from_dict

    name = snapshot.path.name if snapshot.path is not None else f"t = {snapshot.time!r} s"
    overrides, inputs = held_input_overrides(system_from_dict(snapshot.system), overrides)
    if scenario is None and plant is None and controller is None and not native:
        system = system_from_dict(override_data(snapshot.system, overrides))
        label = f"continued from {name}"
    else:
        system, label, _ = _study(
            scenario, overrides, plant, controller, False, ssp_dir, ssp_allow_outside, native
        )[0]
        label = f"{label} (continued from {name})"
    check_snapshot(snapshot, system)
    return [(system, label, "")], inputs


def _initial_states(
    runs: Sequence[tuple[System, str, str]], given: Mapping[str, Path] | None, from_snapshot: bool
) -> dict[str, Path]:
    """``initial_fmu_states`` checked: instances of the runs, files that are there, no snapshot."""
    from ...snapshot import SnapshotError, check_snapshot_times

    seeds = {str(name): Path(os.path.abspath(path)) for name, path in (given or {}).items()}
    if not seeds:
        return seeds
    if from_snapshot:
        raise SnapshotError("a run goes on from a snapshot or starts from FMU states, not both")
    for system, _, _ in runs:
        unknown = sorted(set(seeds) - set(system.names))
        if unknown:
            raise SnapshotError(f"initial FMU state of {', '.join(unknown)}: no such instance")
        check_snapshot_times(system, ())  # every component can take a state
    for name, path in seeds.items():
        if not path.is_file():
            raise SnapshotError(f"initial FMU state of {name}: {path} is not a file")
    return seeds


def _check_times(runs: Sequence[tuple[System, str, str]], times: Sequence[float]) -> None:
    """Refuse snapshot times a run cannot take
    (:func:`softarm.orchestrator.snapshot.check_snapshot_times`)."""
    from ...snapshot import check_snapshot_times

    for system, _, _ in runs:
        check_snapshot_times(system, times)


# --------------------------------------------------------------------------------- running
def overrides_of(values: Overrides) -> list[str]:
    """``set=`` as ``instance.name=value`` strings (the ``--set`` form).

    Parameters
    ----------
    values : mapping or sequence of str, optional
        ``{"experiment.stop": 2.0, "controller.K_s1": 5}`` or ``["experiment.stop=2.0", ...]``.
        A value may be a number, a bool, a string, or (``experiment.order``) a list of instance names.

    Raises
    ------
    ApiError
        Not a mapping or a sequence of strings; a value of another type.
    """
    if values is None:
        return []
    if isinstance(values, str):
        raise ApiError(f"set={values!r}: give a dict {{'instance.name': value}} or a list of 'name=value'")
    if not isinstance(values, Mapping):
        items = list(values)
        bad = [v for v in items if not isinstance(v, str)]
        if bad:
            raise ApiError(f"set: {bad[0]!r} is not an 'instance.name=value' string")
        return items
    out = []
    for name, value in values.items():
        if _is_bool(value):
            text = "true" if value else "false"
        elif isinstance(value, numbers.Integral):  # int, and NumPy's integers
            text = repr(int(value))
        elif isinstance(value, numbers.Real):  # float, and NumPy's floats (whose repr is np.float64(...))
            text = repr(float(value))  # round-trips exactly
        elif isinstance(value, str):
            text = f'"{value}"' if '"' not in value else f"'{value}'"
        elif isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
            text = ",".join(value)
        else:
            raise ApiError(
                f"set[{name!r}] = {value!r}: a value is a number, a bool, a string or a list of names"
            )
        out.append(f"{name}={text}")
    return out


def _is_bool(value: object) -> bool:
    """A bool, or NumPy's (``np.True_``), without importing NumPy (which the API loads lazily)."""
    return isinstance(value, bool) or getattr(getattr(value, "dtype", None), "kind", None) == "b"


def _prepare(
    scenario: str | None,
    overrides: Sequence[str],
    plant: Path | None,
    controller: Path | None,
    *,
    ssp_dir: Path | None = None,
    ssp_allow_outside: bool = False,
    memo: dict | None = None,
) -> tuple[System, str]:
    """The checked system (:func:`softarm.orchestrator.study.preflight.prepare_system`)."""
    from ..preflight import prepare_system

    return prepare_system(
        scenario,
        overrides,
        plant,
        controller,
        ssp_dir=ssp_dir,
        ssp_allow_outside=ssp_allow_outside,
        report=lambda line: print(line, file=sys.stderr),
        memo=memo,
    )


def _study(
    scenario: str | None,
    overrides: Sequence[str],
    plant: Path | None,
    controller: Path | None,
    companion: bool,
    ssp_dir: Path | None,
    ssp_allow_outside: bool,
    native: bool = False,
) -> list[tuple[System, str, str]]:
    """The checked runs of a study: ``(system, label, sub-folder)``, the main run first ("");
    ``native``: softarm's own FMUs replaced by the native ones (built when missing)."""
    from ..native import use_native
    from ..runs import COMPANIONS

    memo: dict = {}  # each FMU file checked once for the run and its companion
    system, label = _prepare(
        scenario,
        overrides,
        plant,
        controller,
        ssp_dir=ssp_dir,
        ssp_allow_outside=ssp_allow_outside,
        memo=memo,
    )
    runs = [(system, label, "")]
    if label in COMPANIONS and companion:
        twin = COMPANIONS[label]
        own = {o.partition("=")[0].strip() for o in twin.overrides}  # the companion's own values win
        other, _ = _prepare(
            twin.scenario,
            [*(o for o in overrides if o.partition("=")[0].strip() not in own), *twin.overrides],
            plant,
            controller,
            ssp_dir=ssp_dir,
            ssp_allow_outside=ssp_allow_outside,
            memo=memo,
        )
        twin_label = (
            twin.scenario if twin.directory == twin.scenario else f"{twin.scenario} ({twin.directory})"
        )
        runs.append((other, twin_label, twin.directory))
    return [(use_native(system), label, rel) for system, label, rel in runs] if native else runs


def print_unconnected(system: System) -> None:
    """One line on stderr naming the inputs that no connection drives (held at their start values),
    unless the study leaves them so on purpose (:mod:`softarm.orchestrator.study.held`)."""
    from ...console import MESSAGES_SHOWN
    from ..held import unintended_inputs

    names = unintended_inputs(system)
    if names:
        listed = ", ".join(names[:MESSAGES_SHOWN]) + (", ..." if len(names) > MESSAGES_SHOWN else "")
        print(f"  {len(names)} input(s) not connected, held at their start values: {listed}", file=sys.stderr)


def run_into_folder(
    scenario: str | None,
    overrides: Sequence[str],
    out: Path,
    *,
    plant: Path | None = None,
    controller: Path | None = None,
    companion: bool = True,
    jobs: int | None = None,
    draw: bool = True,
    discard_previous: bool = False,
    ssp_dir: Path | None = None,
    ssp_allow_outside: bool = False,
    native: bool = False,
    stop: StopToken | None = None,
    snapshot_at: Sequence[float] = (),
    from_snapshot: Path | None = None,
    initial_states: Mapping[str, Path] | None = None,
    csv: bool = False,
) -> StudyOutcome:
    """``softarm run``: the study's runs in child processes, committed into ``out`` as one.

    Every check comes first (nothing is touched when one fails); the runs write into a staging folder
    that replaces ``out`` only when all are complete (:func:`softarm.orchestrator.runner.run_study`).

    Parameters
    ----------
    scenario, overrides, plant, controller, companion
        As for :func:`run` (``overrides`` in the ``--set`` form, :func:`overrides_of`).
    out
        The result folder.
    jobs
        Runs at the same time (default: one per usable core).
    draw
        Draw the figures.
    discard_previous
        If the study does not finish, remove the previous results in ``out`` too.
    ssp_dir, ssp_allow_outside
        Where an ``.ssp`` scenario's FMUs are unpacked; accept sources outside the archive.
    native
        Run softarm's native C FMUs instead of the pythonfmu FMUs (built when missing).
    stop
        Stop requests from elsewhere (another thread): the runs stop at their next communication point,
        as on SIGINT (which stops them either way).
    snapshot_at
        Times [s] at which every run writes a snapshot into its folder (``softarm run --snapshot-at``).
    from_snapshot
        A snapshot file to go on from (``--from-snapshot``): one run, no companion; its system is the
        snapshot's with ``overrides``, or the scenario's when ``scenario``, ``plant``, ``controller`` or
        ``native`` is given.
    initial_states
        ``{instance: FMU state file}`` (``--initial-fmu-state``): those instances start from these
        states, put in after initialisation (e.g. fmusim's ``--final-fmu-state-file`` of the same FMU).
    csv
        Also write ``results.csv`` and ``exchange.csv`` (the text of ``results.npz`` and
        ``exchange.npz``, which are written either way).

    Returns
    -------
    softarm.orchestrator.runner.StudyOutcome
        How it ended (``"ok"``, ``"failed"``, ``"interrupted"``), where the files are, every run's report;
        ``softarm run`` prints it (:func:`softarm.orchestrator.study.app.cli.report_study`).
    """
    from ...outdir import pause_point
    from ...runner import StudyOutcome, start_processes, study_output, usable_cores
    from ...stopping import stop_requests
    from ..products import REF
    from ..runs import COMPANIONS, RUN_FILES

    # from the first instruction a stop signal is a request, never lost: the checks and builds below run
    # to their end (a second one interrupts them at once), then nothing is started
    with stop_requests(stop, raise_on_second=True) as early:
        pause_point("start")  # test hook: a signal from here on is a request
        run_dirs = tuple(c.directory for c in COMPANIONS.values())
        # before the preflight builds or loads anything; run_study locks and checks the folder (once)
        output = study_output(out, jobs, RUN_FILES, run_dirs)
        # the runs' processes start now, so that their start-up overlaps the checks below (runner.py)
        companion = companion and from_snapshot is None  # a snapshot continues one run
        expected = 2 if (scenario or "default") in COMPANIONS and companion else 1
        processes = start_processes(min(expected, jobs or usable_cores()), REF)
        try:
            if from_snapshot is not None:
                from ...snapshot import read_snapshot

                from_snapshot = Path(os.path.abspath(from_snapshot))
                runs, inputs = _continued(
                    read_snapshot(from_snapshot), scenario, overrides, plant, controller, ssp_dir,
                    ssp_allow_outside, native,
                )  # fmt: skip
            else:
                inputs = {}
                runs = _study(
                    scenario, overrides, plant, controller, companion, ssp_dir, ssp_allow_outside, native
                )
            if snapshot_at:
                _check_times(runs, snapshot_at)
            seeds = _initial_states(runs, initial_states, from_snapshot is not None)
            if early.requested:  # nothing was touched yet: the folder is locked and checked by run_study
                return StudyOutcome("interrupted", output.out, None, stopped_by=early.describe())
            return _run_study(
                runs, out, jobs, draw, discard_previous, processes, output, early, csv, tuple(snapshot_at),
                str(from_snapshot) if from_snapshot is not None else None, inputs,
                {name: str(path) for name, path in seeds.items()},
            )  # fmt: skip
        finally:
            for process in processes:
                process.close()


def _run_study(
    runs: list, out: Path, jobs: int | None, draw: bool, discard_previous: bool, processes: list,
    output: Any, stop: StopToken, csv: bool = False, snapshot_at: tuple[float, ...] = (),
    resume: str | None = None, resume_inputs: dict[str, dict[str, Any]] | None = None,
    initial_states: dict[str, str] | None = None,
) -> StudyOutcome:  # fmt: skip
    """:func:`run_into_folder`'s runs after its checks (``runs`` as :func:`_study` gives them; every run
    takes the snapshots ``snapshot_at``, the main run goes on from the snapshot file ``resume`` with
    the held inputs ``resume_inputs``)."""
    from ...runner import StudyRun, run_study
    from ..products import REF
    from ..runs import COMPANIONS, RUN_FILES

    run_dirs = tuple(c.directory for c in COMPANIONS.values())
    comparison = None
    if len(runs) > 1:
        twin = COMPANIONS[runs[0][1]]
        comparison = (twin.directory, *twin.figure)
    print_unconnected(runs[0][0])
    return run_study(
        [
            StudyRun(
                system,
                label,
                rel,
                snapshot_at,
                resume if rel == "" else None,
                resume_inputs or {},
                initial_states or {},
            )
            for system, label, rel in runs
        ],
        out,
        jobs=jobs,
        draw=draw,
        discard_previous=discard_previous,
        comparison=comparison,
        run_files=RUN_FILES,
        run_dirs=run_dirs,
        validate=False,  # the preflight has validated every FMU
        products=REF,  # exchange.npz, Figs 4-7 and the comparison figure
        processes=processes,
        output=output,
        stop=stop,
        csv=csv,
    )


def _run_in_memory(
    system: System,
    label: str,
    name: str,
    stop: StopToken | None = None,
    snapshot_at: Sequence[float] = (),
    resume: Snapshot | None = None,
    resume_inputs: Mapping[str, Mapping[str, Any]] | None = None,
    initial_states: Mapping[str, bytes] | None = None,
) -> RunResult:
    """One run in this process; nothing written (``stop``: polled by the master; None: the master
    handles Ctrl-C itself; ``snapshot_at``, ``resume``, ``resume_inputs``: the snapshots to take, the
    one to go on from and the held inputs set then)."""
    from ...console import MESSAGES_SHOWN, print_messages
    from ...master import simulate
    from ...provenance import run_metadata
    from ...runner import ProductError
    from ..held import held_reasons
    from ..products import RUN_PRODUCTS

    started = time.perf_counter()
    results = simulate(
        system,
        progress_every=200,
        raise_on_error=False,
        validate=False,
        stop=stop,
        snapshot_at=snapshot_at,
        resume=resume,
        resume_inputs=resume_inputs,
        initial_states=initial_states,
    )
    wall = time.perf_counter() - started
    exchange, derived = None, {}
    table_name = Path(RUN_PRODUCTS.table).stem
    reason = RUN_PRODUCTS.applies(system)
    if reason is None and len(results):
        try:
            exchange = RUN_PRODUCTS.derive(results, system)
            derived[table_name] = "computed (not written)"
        except ProductError as exc:  # e.g. a swapped-in controller without the diagnostics
            derived[table_name] = f"not computed: {exc}"
    else:
        derived[table_name] = f"not computed: {reason or 'no row was recorded'}"
    meta = run_metadata(system, label, results, wall, derived, held=held_reasons(system))  # no files
    if results.messages:  # a clipped or clamped run does not pass unseen (all of them in .metadata)
        print_messages(list(results.messages)[:MESSAGES_SHOWN], Path("metadata"))
    table, units = _frame(results)
    return RunResult(
        name, label, table, units, _exchange_frame(exchange), meta, system, tuple(results.snapshots)
    )


def run(
    scenario: str | Path | None = None,
    *,
    set: Overrides = None,  # the name of `softarm run --set`
    plant: str | Path | None = None,
    controller: str | Path | None = None,
    out: str | Path | None = None,
    companion: bool = True,
    native: bool = False,
    stop: StopToken | None = None,
    snapshot_at: float | Sequence[float] | None = None,
    from_snapshot: str | Path | Snapshot | None = None,
    initial_fmu_states: Mapping[str, str | Path] | None = None,
) -> StudyResult:
    """Run a scenario (and its companion run) and return its results.

    Parameters
    ----------
    scenario : str or Path, optional
        A shipped scenario (:func:`scenarios`), a ``.toml`` system description or an ``.ssp`` archive;
        default ``"default"`` (with ``from_snapshot``: the snapshot's own system).
    set : dict or sequence of str, optional
        Parameter and experiment changes: ``{"experiment.stop": 2.0, "controller.K_s1": 5.0}`` (see
        :func:`parameters`), or ``["experiment.stop=2.0"]`` as for ``--set``.
    plant, controller : str or Path, optional
        FMUs that replace the scenario's plant or controller (same contract, or renamed in the scenario).
    out : str or Path, optional
        None: the runs step in this process and nothing is written to disk. A folder: the same
        transactional write as ``softarm run --out`` (child processes, a staging folder that replaces
        ``out`` only when every run is complete), and the result is read back from it.
    companion : bool
        Also run the scenario's reference run (the default study's constant-stiffness run B, needed by
        AC7; the disturbance demo's run without pulses).
    native : bool
        Run softarm's native C FMUs (the same models in C, no Python; built when missing) instead of the
        pythonfmu FMUs.
    stop : StopToken, optional
        ``stop.request()`` (from another thread, a notebook's interrupt handler) ends the run at its next
        communication point, never inside an FMU; the runs not yet started are not run. Without one,
        Ctrl-C does the same.
    snapshot_at : float or sequence of float, optional
        Communication points [s] at which every run takes a snapshot (docs: Snapshots), listed in
        :attr:`RunResult.snapshots` (written into the run's folder with ``out``). The run's rows are
        the same bit for bit as without.
    from_snapshot : str, Path or Snapshot, optional
        Go on from this snapshot (a file, or a :class:`~softarm.orchestrator.snapshot.Snapshot` of a
        result): one run, no companion, stepped from the snapshot's time on; its table starts with the
        rows the snapshot holds (those before its time), so it is bit for bit the uninterrupted run's
        whole table (``metadata["rows_from_snapshot"]`` counts the rows taken from it). ``set`` may
        change only what FMI allows after initialisation (tunable parameters, inputs no connection
        drives, ``experiment.stop``).
    initial_fmu_states : dict of str to str or Path, optional
        ``{instance: FMU state file}``: these instances start from these serialized FMU states, put in
        once every instance is initialised (an fmusim ``--final-fmu-state-file``, or a snapshot's
        ``fmu-states/<instance>.fmustate``, of the same FMU); the run starts at ``experiment.start``.

    Returns
    -------
    StudyResult
        The runs' tables, exchange tables and metadata; ``verify()``, ``plot()``.

    Raises
    ------
    softarm.orchestrator.preflight.PreflightError
        A problem found before anything ran (every one listed, e.g. an unknown parameter).
    softarm.orchestrator.snapshot.SnapshotError
        Before anything ran: a snapshot time off the grid, a snapshot that is cut or altered, of other
        FMUs, of another system or softarm version, or a change FMI does not allow after initialisation.
    Interrupted
        The run was stopped (``stop``, Ctrl-C, SIGTERM): ``.result`` holds what it recorded (a
        :class:`StudyResult`; None: nothing). A ``KeyboardInterrupt``.
    RunFailedError
        A run failed (its partial results in ``.result``).
    """
    from ...snapshot import Snapshot, read_snapshot

    overrides = overrides_of(set)
    times = snapshot_times(snapshot_at)
    plant_path = Path(plant) if plant is not None else None
    controller_path = Path(controller) if controller is not None else None
    spec = str(scenario) if scenario is not None else None
    with contextlib.ExitStack() as stack:
        ssp_dir = None
        if spec is not None and spec.endswith(".ssp"):
            ssp_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="softarm_ssp_")))
        snapshot = None
        if from_snapshot is not None:
            snapshot = from_snapshot if isinstance(from_snapshot, Snapshot) else read_snapshot(from_snapshot)
        if out is not None:
            folder = Path(os.path.abspath(out))
            resume_file = None
            if snapshot is not None:
                resume_file = snapshot.path
                if resume_file is None:  # one in memory: the run's process reads it from a file
                    where = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="softarm_snap_")))
                    resume_file = snapshot.write(where / "resume.snapshot")
            outcome = run_into_folder(
                spec, overrides, folder, plant=plant_path, controller=controller_path, companion=companion,
                ssp_dir=ssp_dir, native=native, stop=stop, snapshot_at=times, from_snapshot=resume_file,
                initial_states={k: Path(v) for k, v in (initial_fmu_states or {}).items()},
            )  # fmt: skip
            if outcome.ok:
                return load(folder)
            _raise_unfinished(outcome)
        inputs: dict[str, dict[str, Any]] = {}
        if snapshot is not None:
            runs, inputs = _continued(
                snapshot, spec, overrides, plant_path, controller_path, ssp_dir, False, native
            )
        else:
            runs = _study(spec, overrides, plant_path, controller_path, companion, ssp_dir, False, native)
        if times:
            _check_times(runs, times)
        seeds = _initial_states(
            runs, {k: Path(v) for k, v in (initial_fmu_states or {}).items()}, snapshot is not None
        )
        states = {name: path.read_bytes() for name, path in seeds.items()}
        print_unconnected(runs[0][0])
        done: dict[str, RunResult] = {}  # the main run first (runs[0]), then its companion
        with deferred_interrupt(stop) as token:
            for system, label, rel in runs:
                if token.requested and done:  # stopped: the runs not started are not run
                    break
                done[rel or MAIN_RUN] = _run_in_memory(
                    system, label, rel or MAIN_RUN, token, times, snapshot if rel == "" else None, inputs,
                    states,
                )  # fmt: skip
        study = StudyResult(done)
        failed = [r for r in done.values() if r.status != "ok"]
        stopped = [r for r in failed if r.status == "interrupted"]
        if stopped or len(done) < len(runs):
            first = (stopped or failed or [study.main])[0]
            error = (first.metadata.get("error") or {}).get("message", f"stopped by {token.describe()}")
            raise Interrupted(f"{first.label} interrupted: {error}", study)
        if failed:
            first = failed[0]
            error = (first.metadata.get("error") or {}).get("message", first.status)
            raise RunFailedError(f"{first.label} {first.status}: {error}", study)
        return study


def _raise_unfinished(outcome: StudyOutcome) -> NoReturn:
    """:class:`Interrupted` or :class:`RunFailedError` for a study into a folder that did not finish,
    with the rows its runs kept (read from the partial folder)."""
    if outcome.folder is None:
        said = f"stopped by {outcome.stopped_by} before the run started"
        raise Interrupted(f"{said}; {outcome.target} is untouched")
    partial = _partial_study(outcome)
    why = "; ".join(
        f"{r.label} {r.report.status}: {r.report.error_text}"
        for r in outcome.runs
        if r.report is not None and not r.report.ok
    ) or (outcome.error or "")
    where = f"the partial results are in {outcome.folder}"
    if outcome.status == "interrupted":
        raise Interrupted(f"{why or f'stopped by {outcome.stopped_by}'} ({where})", partial)
    raise RunFailedError(f"{why or 'the study did not finish'} ({where})", partial)


def _partial_study(outcome: StudyOutcome) -> StudyResult | None:
    """The rows each run of an unfinished study kept in its partial folder (``rows.npz`` or
    ``results.npz``, or ``results.csv`` of an earlier run), as a :class:`StudyResult` of tables in
    memory (``directory`` None: the folder is not a complete run, ``verify()`` works on the tables);
    None: the main run kept no rows."""
    import pandas as pd

    from ...results import CSV_NAME, RECORDED_NAME, RESULTS_NAME, read_recorded, read_results
    from ...system import system_from_dict
    from ..products import RUN_PRODUCTS
    from ..runs import read_metadata

    if outcome.folder is None:
        return None
    found: dict[str, RunResult] = {}
    for run in sorted(outcome.runs, key=lambda r: r.rel != ""):  # the main run first
        folder = outcome.folder / run.rel
        meta = read_metadata(folder) or {}
        if (folder / RECORDED_NAME).is_file():
            results = read_recorded(folder)
        elif (folder / RESULTS_NAME).is_file() or (folder / CSV_NAME).is_file():
            results = read_results(folder)
        elif meta.get("system"):  # it failed before its first row: its metadata say what happened
            results = None
        else:
            continue
        system = system_from_dict(meta["system"])
        exchange = None
        if results is not None and RUN_PRODUCTS.applies(system) is None and len(results):
            with contextlib.suppress(OrchestratorError):  # e.g. a controller without the diagnostics
                exchange = RUN_PRODUCTS.derive(results, system)
        if results is None:
            table, units = pd.DataFrame(), {}
        else:
            table, units = _frame(results)
        name = run.rel or MAIN_RUN
        found[name] = RunResult(name, run.label, table, units, _exchange_frame(exchange), meta, system)
    return StudyResult(found) if MAIN_RUN in found else None


# --------------------------------------------------------------------------------- sweeps
def ensure_fmus() -> Path:
    """Build softarm's FMUs if any is missing or older than its source; return their folder."""
    from ....fmus.build import build_all, default_fmu_dir
    from ..runs import load_scenario, stale_fmus

    fmu_dir = default_fmu_dir()
    stale = {
        p for name in ("default", "disturbance") for p in stale_fmus(load_scenario(name, fmu_dir)[0], fmu_dir)
    }
    if stale:
        names = ", ".join(sorted(p.name for p in stale))
        print(
            f"building the FMUs into {fmu_dir} (missing or older than their source: {names})", file=sys.stderr
        )
        build_all(fmu_dir)
    return fmu_dir


def sweep_outcome(
    description: str | Path | Mapping[str, Any],
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    serial: bool = False,
    resume: bool = False,
    draw: bool = True,
    log: Callable[[str], None] | None = None,
    native: bool = False,
    stop: StopToken | None = None,
    from_snapshot: str | Path | None = None,
) -> SweepOutcome:
    """``softarm sweep``: check a sweep description, run it into ``out``, return how it ended.

    Parameters
    ----------
    description, workers, scheduler
        As for :func:`sweep`.
    out
        The result folder.
    serial
        Run the samples one by one in this process (no Dask cluster).
    resume
        Run only the samples missing in ``out``.
    draw
        Draw the sweep's figures.
    log
        Where the one-line summary of the description goes (default: stderr).
    native
        Run softarm's native C FMUs (``softarm build --native``; built when missing) instead of the
        pythonfmu FMUs.
    stop
        Stop requests from elsewhere (another thread): the sweep stops as on Ctrl-C.
    from_snapshot
        As for :func:`sweep` (the description's ``from_snapshot``, given here instead).

    Returns
    -------
    softarm.orchestrator.study.sweep.runner.SweepOutcome
        How it ended (``status``: ``"ok"``, ``"failed"``, ``"interrupted"``), its folder, table, counts
        and files; ``softarm sweep`` prints it.

    Raises
    ------
    ApiError
        ``workers`` < 1, or options that exclude each other.
    softarm.orchestrator.study.sweep.description.SweepDescriptionError
        Every problem of the description.
    """
    from ..sweep.description import check_sweep, load_sweep
    from ..sweep.runner import run_sweep

    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1
    ):
        raise ApiError(f"workers must be a whole number >= 1, got {workers!r}")
    if serial and (scheduler or workers):
        raise ApiError("serial runs in this process; it takes no scheduler or workers")
    if scheduler and workers:
        raise ApiError("workers sizes the local cluster; an external scheduler has its own")
    fmu_dir = ensure_fmus()
    if from_snapshot is not None:  # the description's key, given here: one path for both
        import tomllib

        from ..sweep.description import resolve_sweep_path

        source, base_dir = "the sweep description given", Path.cwd()
        if not isinstance(description, Mapping):
            source, path = str(description), resolve_sweep_path(description)
            description = tomllib.loads(path.read_text(encoding="utf-8"))
            base_dir = path.resolve().parent  # its base is relative to the file, as load_sweep has it
        description = {**description, "from_snapshot": os.path.abspath(from_snapshot)}
        spec, system = check_sweep(description, source, base_dir, fmu_dir, native)
    elif isinstance(description, Mapping):
        spec, system = check_sweep(description, "the sweep description given", Path.cwd(), fmu_dir, native)
    else:
        spec, system = load_sweep(description, fmu_dir, native)
    say = log or (lambda line: print(line, file=sys.stderr))
    say(
        f"sweep {spec.source}: {spec.size} samples ({len(spec.grid)} grid axes, {len(spec.draws)} random "
        f"parameters) of {spec.base} (base experiment "
        f"{system.experiment.stop - system.experiment.start:g} s), into {out}"
    )
    return run_sweep(
        spec,
        system,
        out,
        scheduler=scheduler,
        workers=workers,
        serial=serial,
        resume=resume,
        draw=draw,
        stop=stop,
    )


def sweep(
    description: str | Path | Mapping[str, Any],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    out: str | Path | None = None,
    serial: bool = False,
    stop: StopToken | None = None,
    from_snapshot: str | Path | None = None,
    native: bool = False,
) -> pd.DataFrame:
    """Run a parameter grid / Monte Carlo sweep of co-simulations on Dask; return its result table.

    Parameters
    ----------
    description : str, Path or dict
        A shipped study (``"gains"``, ``"robustness"``), a sweep ``.toml`` file, or a dict of the same
        form (relative paths in it are taken from the current folder).
    workers : int, optional
        Local cluster size (default: one worker process per core).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler instead of a local cluster.
    out : str or Path, optional
        Result folder (``samples.csv``, Parquet, metadata, figures, as ``softarm sweep --out``); None:
        a temporary folder, removed before returning (nothing kept on disk).
    serial : bool
        Run the samples one after the other in this process (no Dask), as ``softarm sweep --serial``.
    stop : StopToken, optional
        ``stop.request()`` (from another thread) stops the sweep: no sample is started after it, the
        samples in flight are cancelled (serially: the one running stops at its next communication
        point and is not a result). Without one, Ctrl-C does the same.
    from_snapshot : str or Path, optional
        A snapshot of the base (``softarm run --snapshot-at``): every sample goes on from its time, with
        the rows and metrics of running it from 0 (docs: Snapshots). The sweep may then vary only what
        FMI allows after initialisation: tunable parameters, inputs that no connection drives (held
        references, external torques) and ``experiment.stop``. Also the description's key
        ``from_snapshot``.
    native : bool
        Run softarm's native C FMUs instead of the pythonfmu FMUs (as ``softarm sweep --native``).

    Returns
    -------
    pandas.DataFrame
        One row per sample: its parameters, ``status``, ``error`` and the metrics (NaN where a check
        does not apply to the run).

    Raises
    ------
    Interrupted
        The sweep was stopped (``stop``, Ctrl-C, SIGTERM); a ``KeyboardInterrupt``. Its ``.result`` is
        the :class:`~softarm.orchestrator.study.sweep.runner.SweepOutcome`: ``.frame`` holds the finished
        samples. With ``out``, they are kept in the partial folder ``OUT.partial-<time>`` beside it
        (``.result.out_dir``), which ``softarm sweep ... --resume`` continues; ``out`` keeps what it held.
    """
    with contextlib.ExitStack() as stack:
        if out is None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="softarm_sweep_"))) / "sweep"
        else:
            folder = Path(os.path.abspath(out))
        from ..sweep.runner import SweepNotStartedError

        try:
            outcome = sweep_outcome(
                description,
                folder,
                workers=workers,
                scheduler=scheduler,
                serial=serial,
                draw=out is not None,
                stop=stop,
                from_snapshot=from_snapshot,
                native=native,
            )
        except SweepNotStartedError as exc:  # stopped while connecting: nothing was run or changed
            raise Interrupted(str(exc)) from None
        if outcome.interrupted:  # the finished samples kept, with the folder (removed if temporary)
            raise Interrupted(
                f"the sweep was stopped: {outcome.not_run} of {outcome.total} samples not run",
                dataclasses.replace(outcome, frame=outcome.frame.copy()),
            )
        return outcome.frame.copy()
