"""The paper's study on top of the generic master: scenarios, runs, result files, acceptance, figures.

The generic pieces (:mod:`orchestrator.system`, :mod:`orchestrator.master`) know nothing of arms; this
module knows the roles ``plant`` and ``controller`` of the FMU contract and turns a run into the files a user
reads: ``results.npz`` + ``units.json`` (every recorded variable), ``exchange.npz`` (docs/model.md: the
exchange format), their CSV text on request (``results.csv``, ``exchange.csv``), ``metadata.json`` and
the figures.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import OrchestratorError
from ..outdir import METADATA_NAME
from ..results import CSV_NAME, RESULTS_NAME, UNITS_NAME, Results
from ..snapshot import SNAPSHOT_PATTERN
from ..system import System, load_system

if TYPE_CHECKING:
    import numpy as np  # imported where used: `softarm --help` and `verify` start without it

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
DEFAULT_SCENARIO = "default"


@dataclass(frozen=True)
class Companion:
    """A reference run written into a sub-folder of a run, to compare positions with (run B).

    Attributes
    ----------
    scenario
        Shipped scenario the reference run starts from.
    directory
        Sub-folder of the main run's folder.
    overrides
        ``instance.param=value`` changes applied after the main run's own ``--set`` values.
    figure
        File name and title of the ``q^A - q^B`` figure.
    """

    scenario: str
    directory: str
    overrides: tuple[str, ...]
    figure: tuple[str, str]


#: run B of the default study (AC7, the decoupling figure) and the pulse-free twin of the disturbance demo
COMPANIONS = {
    "default": Companion(
        "constant-stiffness",
        "constant-stiffness",
        (),
        ("fig_decoupling.png", "decoupling: effect of the stiffness steps on position"),
    ),
    "disturbance": Companion(
        "disturbance",
        "no-pulse",
        ("pulse.amplitude1=0.0", "pulse.amplitude2=0.0"),
        ("fig_deflection.png", "deflection caused by the torque pulses (soft joints at 30 s, stiff at 35 s)"),
    ),
}
COMPANION_DIR = COMPANIONS["default"].directory
PLANT, CONTROLLER = "plant", "controller"
#: the exchange table a run writes (binary, columnar); its CSV text, written on request
EXCHANGE_NAME, EXCHANGE_CSV_NAME = "exchange.npz", "exchange.csv"
FIGURE_NAMES = ("fig4_positions.png", "fig5_stiffness.png", "fig6_pressures.png", "fig7_estimates.png")
#: every file a run may write into its folder
RUN_FILES = (
    RESULTS_NAME,
    CSV_NAME,
    UNITS_NAME,
    EXCHANGE_NAME,
    EXCHANGE_CSV_NAME,
    METADATA_NAME,
    *FIGURE_NAMES,
    *(c.figure[0] for c in COMPANIONS.values()),
    SNAPSHOT_PATTERN,  # the snapshots a run takes (softarm run --snapshot-at)
)


class StudyError(OrchestratorError):
    """A scenario cannot be found, or results do not hold what the study needs."""


def scenario_names() -> tuple[str, ...]:
    """Names of the scenarios shipped with softarm (``softarm run NAME``)."""
    return tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))


def default_fmu_dir() -> Path:
    """Where ``softarm build`` writes the FMUs (:func:`softarm.fmus.build.default_fmu_dir`)."""
    from ...fmus.build import default_fmu_dir as fmu_dir

    return fmu_dir()


def load_scenario(spec: str | Path | None, fmu_dir: Path) -> tuple[System, str]:
    """Resolve a scenario given by name, TOML path or SSP archive; return it with a label.

    Parameters
    ----------
    spec
        None (the built-in default), a shipped scenario name, a ``.toml`` file or an ``.ssp`` archive.
    fmu_dir
        Folder substituted for the ``{fmus}`` placeholder of FMU paths.
    """
    name = DEFAULT_SCENARIO if spec is None else str(spec)
    placeholders = {"fmus": fmu_dir}
    if name in scenario_names():
        return load_system(SCENARIO_DIR / f"{name}.toml", placeholders), name
    path = Path(name)
    if path.suffix in (".ssp", ".toml") and not path.is_file():
        raise StudyError(f"no scenario {name!r}: the file {path.resolve()} does not exist")
    if path.suffix == ".ssp":
        from ..ssp import load_ssp

        return load_ssp(path), path.name
    if path.suffix == ".toml" and path.is_file():
        return load_system(path, placeholders), path.name
    raise StudyError(
        f"no scenario {name!r}: give one of {', '.join(scenario_names())}, a .toml file or an .ssp archive"
    )


def missing_fmus(system: System) -> list[Path]:
    """FMU files the system names that do not exist."""
    return [c.fmu for c in system.components if c.fmu is not None and not Path(c.fmu).is_file()]


def stale_fmus(system: System, fmu_dir: Path) -> list[Path]:
    """FMUs in ``fmu_dir`` (ours) that are missing or older than the source they are built from."""
    from ...fmus.build import PACKAGE_ROOT
    from ...fmus.c_sources import python_host_sources

    sources = [p for d in ("plant", "controller", "stimuli", "fmus") for p in (PACKAGE_ROOT / d).glob("*.py")]
    sources += python_host_sources()  # the FMU binary's source
    newest = max((p.stat().st_mtime for p in sources), default=0.0)
    ours = [Path(c.fmu) for c in system.components if c.fmu is not None and Path(c.fmu).parent == fmu_dir]
    return [p for p in ours if not p.is_file() or p.stat().st_mtime < newest]


# --------------------------------------------------------------------------------- parameters
def plant_parameters(system: System):  # -> plant.parameters.ArmParameters
    """The arm of the ``plant`` component: FMU defaults overridden by the scenario's values."""
    from ...fmus.plant_fmu import ARM_PARAMETERS, MUSCLE_PARAMETERS, arm_from_values

    values = {name: default for name, default, *_ in ARM_PARAMETERS}
    values |= {f"{name}{i}": default for i in (1, 2) for name, default, *_ in MUSCLE_PARAMETERS}
    overrides = _parameters(system, PLANT)
    values |= {k: float(v) for k, v in overrides.items() if k in values}
    return arm_from_values(values)


def controller_parameters(system: System):  # -> controller.parameters.ControllerParameters
    """The controller's parameters: FMU defaults overridden by the scenario's values (made once per
    set of values and start time, :func:`_controller`)."""
    start = system.experiment.start
    return _controller(_values_key(_parameters(system, CONTROLLER)), repr(start), start)


#: a parameter's name, its type's name, its ``repr`` and its value
_Keyed = tuple[tuple[str, str, str, Any], ...]


def _values_key(values: Mapping[str, Any]) -> _Keyed:
    """``values`` as a key that tells apart what compares equal but differs (``1``, ``1.0`` and
    ``True``; ``0.0`` and ``-0.0``): name, type, ``repr`` and value of each, in name order."""
    return tuple(sorted((name, type(v).__name__, repr(v), v) for name, v in values.items()))


@functools.lru_cache(maxsize=64)
def _controller(key: _Keyed, start_repr: str, start: float):  # -> ControllerParameters
    """The controller's parameters of the values ``key`` (:func:`_values_key`) and the run's start
    time (with its ``repr``, in the key), remembered (frozen: shared): the samples of a sweep share a
    few controllers, and building one (its validation) costs about 0.1 ms."""
    from ...fmus.controller_fmu import (
        BOOLEAN_PARAMETERS,
        INTEGER_PARAMETERS,
        REAL_PARAMETERS,
        STRING_PARAMETERS,
        parameters_from_values,
    )

    values: dict[str, Any] = {row[0]: row[1] for row in REAL_PARAMETERS + STRING_PARAMETERS}
    values |= {row[0]: row[1] for row in INTEGER_PARAMETERS + BOOLEAN_PARAMETERS}
    values |= {k: v for k, _, _, v in key if k in values}
    return parameters_from_values(values, start)


def _parameters(system: System, role: str) -> Mapping[str, Any]:
    return system.component(role).parameters if role in system.names else {}


# --------------------------------------------------------------------------------- exchange
def exchange_from_results(results: Results, system: System, column_major: bool = False) -> np.ndarray:
    """The the exchange format (docs/model.md) exchange table of a run of the arm loop.

    Row k holds q_k (plant outputs at t_k), the references and P_k the controller computed at t_k,
    the Pi_hat used for P_k, and ``S_k = 2 K R (l_a(q_k) P_ka + l_b(q_k) P_kb)``: the true stiffness at
    the sampled posture with the pressures applied on [t_k, t_k+1), from the plant's muscle parameters.
    (The plant's own S output at t_k is the one behind P_k-1, as a sensor would see it.)

    ``column_major``: the table in column-major (Fortran) order, each column contiguous, as the
    metrics read it (:func:`.metrics.evaluate`, the same values in either layout); else row-major.
    """
    from ...plant.actuator import pair_stiffness
    from .direct import EXCHANGE_COLUMNS

    sources = {"t": "time"}
    # the joint state as the controller received it: in SI even when the plant's own outputs are in
    # other units or directions (connections that convert); the same values otherwise (a connected
    # input equals its source output in every row)
    sources |= {
        n: f"{CONTROLLER}.{n}" if f"{CONTROLLER}.{n}" in results.columns else f"{PLANT}.{n}"
        for n in ("q1", "q2", "q1dot", "q2dot")
    }
    sources |= {n: f"{CONTROLLER}.{n}" for n in ("q1d", "q2d", "Sd1", "Sd2", "P1a", "P1b", "P2a", "P2b")}
    sources |= {f"pihat{j}": f"{CONTROLLER}.pihat{j}" for j in range(1, 9)}
    missing = sorted(v for v in sources.values() if v != "time" and v not in results.columns)
    if missing:
        raise StudyError(f"the run did not record {missing}, which the exchange format needs")
    import numpy as np

    # one contiguous row per exchange column: each written in one pass, and read so by the stiffness
    columns = np.empty((len(EXCHANGE_COLUMNS), len(results)))
    where = {name: j for j, name in enumerate(EXCHANGE_COLUMNS)}
    for name, source in sources.items():
        columns[where[name]] = results[source]
    arm = plant_parameters(system)
    for i, muscle in ((1, arm.joint1), (2, arm.joint2)):
        qi, pa, pb = (columns[where[n]] for n in (f"q{i}", f"P{i}a", f"P{i}b"))
        # elementwise: the same operations in the same order as for one float, so the same bits
        columns[where[f"S{i}"]] = pair_stiffness(qi, pa, pb, muscle)  # type: ignore[arg-type]
    return columns.T if column_major else np.ascontiguousarray(columns.T)


def exchange_file(directory: Path) -> Path | None:
    """The exchange table of a result folder: ``exchange.npz``, else ``exchange.csv`` (a folder of
    another tool, or of an earlier softarm); None when it has neither."""
    for name in (EXCHANGE_NAME, EXCHANGE_CSV_NAME):
        if (Path(directory) / name).is_file():
            return Path(directory) / name
    return None


def load_exchange_of(directory: Path) -> np.ndarray:
    """The exchange table of a result folder (:func:`exchange_file`), in ``EXCHANGE_COLUMNS`` order.

    Raises
    ------
    StudyError
        The folder holds no exchange table.
    """
    from .acceptance import load_exchange

    path = exchange_file(directory)
    if path is None:
        raise StudyError(
            f"{directory} holds no {EXCHANGE_NAME} nor {EXCHANGE_CSV_NAME} "
            f"(run `softarm run --out {directory}` first)"
        )
    return load_exchange(path)


def read_exchange(directory: Path) -> dict[str, np.ndarray]:
    """The exchange table of a result folder (:func:`exchange_file`) as ``column -> array``."""
    from .direct import EXCHANGE_COLUMNS

    data = load_exchange_of(directory)
    return {name: data[:, j] for j, name in enumerate(EXCHANGE_COLUMNS)}


# --------------------------------------------------------------------------------- run folders
def companion_of(directory: Path) -> Companion | None:
    """The companion run of the scenario recorded in ``directory``'s metadata.json (None: none)."""
    meta = read_metadata(directory)
    return None if meta is None else COMPANIONS.get(str(meta.get("scenario")))


def _finished(directory: Path) -> bool:
    meta = read_metadata(directory) if exchange_file(directory) is not None else None
    return meta is not None and meta.get("status") == "ok"


def figure_caption(directory: Path) -> str | None:
    """The line heading a run's figures: its scenario, its run folder and the date of the run.

    The run folder is named as the user named it (``results``, ``results/constant-stiffness``), never as
    a path of this machine nor as the staging folder the run is written in; None without metadata.json.
    """
    directory = Path(directory)
    try:
        meta = read_metadata(directory)
    except StudyError:
        meta = None
    if meta is None:
        return None
    from ..outdir import PARTIAL_TAG

    target = Path(str(meta.get("target") or directory.resolve()))
    # the folder the user named: a staging folder's name without its partial tag
    names = [part.split(PARTIAL_TAG)[0] for part in (target.parent.name, target.name)]
    companion = (directory.parent / METADATA_NAME).is_file()  # a companion run lies inside its main run
    run = "/".join(names) if companion else names[1]
    created = str(meta.get("created") or "")
    try:  # the day only: the runs of one study start and end at different minutes
        when = datetime.fromisoformat(created).astimezone(UTC).strftime("%Y-%m-%d")
    except ValueError:
        when = "date unknown"
    return f"scenario {meta.get('scenario', '?')} · run {run} · {when}"


def draw_figures(directory: Path) -> list[Path]:
    """(Re)draw the figures of a result folder; with its scenario's finished companion run beside it,
    also ``q^A - q^B``."""
    from ...controller.parameters import true_pi_new
    from .figures import draw_all

    directory = Path(directory)
    run = read_exchange(directory)
    companion = companion_of(directory)
    if companion is not None and _finished(directory / companion.directory):
        return draw_all(
            run,
            directory,
            pi_true=true_pi_new(),
            run_b=read_exchange(directory / companion.directory),
            comparison=companion.figure,
            caption=figure_caption(directory),
        )
    return draw_all(run, directory, pi_true=true_pi_new(), caption=figure_caption(directory))


# --------------------------------------------------------------------------------- acceptance
def read_metadata(directory: Path) -> dict[str, Any] | None:
    """``metadata.json`` of a result folder (None if there is none).

    Raises
    ------
    StudyError
        The file is not valid JSON or not an object.
    """
    meta_file = Path(directory) / METADATA_NAME
    if not meta_file.is_file():
        return None
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StudyError(f"{meta_file} cannot be read: {exc}") from exc
    if not isinstance(meta, dict):
        raise StudyError(f"{meta_file} does not hold a JSON object")
    return meta


def verify(directory: Path, system: System | None = None) -> list:
    """AC1-AC10 (docs/model.md: the acceptance checks) of the run in ``directory`` (run B read from its
    ``constant-stiffness/``)."""
    directory = Path(directory)
    meta = read_metadata(directory)
    if meta is not None and meta.get("status") != "ok":
        error = meta.get("error") or {}
        last = meta.get("last_row_time")
        rows = "it recorded no row" if last is None else f"its rows end at t = {last} s"
        raise StudyError(
            f"the run in {directory} did not finish (status {meta.get('status')!r}: "
            f"{error.get('message', 'no message')}); {rows} of {meta.get('stop')} s, and AC1-AC10 "
            "need the whole run"
        )
    if system is None and meta is not None:
        from ..system import system_from_dict

        try:
            system = system_from_dict(meta["system"])
        except (KeyError, TypeError) as exc:
            raise StudyError(f"{directory / METADATA_NAME} has no valid 'system' entry ({exc})") from exc
    run_a = load_exchange_of(directory)
    # run B of AC7 is the default study's constant-stiffness run, and only a finished one (a folder
    # without metadata.json, e.g. exchange files from another tool, is taken as it is)
    run_b_dir = directory / COMPANION_DIR
    if meta is None:
        use_b = exchange_file(run_b_dir) is not None
    else:
        companion = COMPANIONS.get(str(meta.get("scenario")))
        if companion is None:  # a scenario file run with its own run B beside it (e.g. a swapped plant)
            use_b = _finished(run_b_dir)
        else:
            use_b = companion.directory == COMPANION_DIR and _finished(run_b_dir)
    run_b = load_exchange_of(run_b_dir) if use_b else None
    return verify_tables(run_a, run_b, system, controller_counters(directory))


def verify_tables(
    run_a: np.ndarray, run_b: np.ndarray | None, system: System | None, counts: Mapping[str, int]
) -> list:
    """The acceptance checks AC1-AC10 of exchange tables, as :func:`verify` computes them for a folder.

    Parameters
    ----------
    run_a, run_b
        Exchange tables of the run and of its constant-stiffness run B (None: AC7 is N/A).
    system
        The system that ran (the controller's parameters), or None (the controller's defaults).
    counts
        The controller's ``n_nu_clamped`` and ``n_saturated`` at the end (:func:`controller_counters`;
        empty when not recorded).
    """
    from .acceptance import CheckResults
    from .metrics import evaluate

    params = controller_parameters(system) if system is not None else None
    counters = (counts["n_nu_clamped"], counts["n_saturated"]) if counts else None
    # the checks behind the sweep metrics too (orchestrator.study.metrics); a list that prints as a table
    return CheckResults(evaluate(run_a, run_b, params=params, counters=counters).checks)


def controller_counters(directory: Path) -> dict[str, int]:
    """AC8's ``n_nu_clamped`` and ``n_saturated``: the controller's counters in the last row of
    ``results.npz`` (else ``results.csv``; they count samples since the start). Empty when the run did
    not record them (another controller, exchange files from another tool): AC8 then judges the
    pressures only."""
    names = {f"{CONTROLLER}.n_nu_clamped": "n_nu_clamped", f"{CONTROLLER}.n_saturated": "n_saturated"}
    binary = Path(directory) / RESULTS_NAME
    if binary.is_file():
        from ..results import read_columns

        try:
            columns, data, _ = read_columns(binary)
        except OrchestratorError as exc:
            raise StudyError(str(exc)) from exc
        if not set(names) <= set(columns) or not len(data):
            return {}
        return {key: int(data[-1, columns.index(name)]) for name, key in names.items()}
    path = Path(directory) / CSV_NAME
    if not path.is_file():
        return {}
    with path.open("rb") as fh:
        header = fh.readline().decode("utf-8", errors="replace").strip().split(",")
        if not set(names) <= set(header):
            return {}
        # the last line only: the file has ~40000 rows of ~60 columns
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - 65536))
        last = fh.read().decode("utf-8", errors="replace").strip().splitlines()[-1].split(",")
    if last == header:
        return {}  # no rows
    if len(last) != len(header):
        raise StudyError(f"{path}: its last row has {len(last)} values for {len(header)} columns")
    try:
        return {key: int(float(last[header.index(name)])) for name, key in names.items()}
    except ValueError:
        raise StudyError(f"{path}: the controller's counters in the last row are not numbers") from None
