"""The native FMUs as an FMI cross-check vendor folder: ``softarm cross-check OUT``.

The FMI cross-check publishes compatibility as a folder tree (its rules, version 4.1, and FMPy's
``python -m fmpy.cross_check.validate_vendor_repo``, which checks a folder against them):

- ``fmus/<FMI version>/<cs|me>/<platform>/softarm/<version>/<model>/``: the FMU, its reference result
  ``<model>_ref.csv`` (at most 10 variables, at most 1 MB), the options it was computed with
  ``<model>_ref.opt`` and, for a model with inputs, the input signals ``<model>_in.csv``;
- ``results/<FMI version>/<cs|me>/<platform>/<importer>/<version>/softarm/<version>/<model>/``: how an
  importing tool did on that FMU: the file ``passed`` (or ``failed``), its output ``<model>_out.csv``
  and a ``ReadMe.md`` saying how it ran.

The references are the default study's closed loop (the controller and the plant, Gauss-Seidel, 1 ms),
run by softarm's master with the native FMUs for a short time (:data:`STOP`) and with every FMU at its own
start values (a cross-check importer sets no parameters: the arm starts at rest, not on the reference
trajectory as in the study). Each FMU's inputs in that run are its ``_in.csv``, so that the FMU alone,
driven by them, gives back its reference. The importer of ``results/`` is FMPy, on the platform this
machine runs (``linux64`` and ``x86_64-linux`` on an x86-64 Linux machine); each FMU is simulated on its own
from its ``_in.csv`` and judged against its ``_ref.csv`` by FMPy's ``validate_result``, the validator's own
criterion (at most 10 % of the samples outside a band of 10 % of the signal's range).

Platform folders: FMI 2.0 FMUs under ``linux64`` and ``win64``, the layout's names, and ``aarch64-linux``,
the folder name of the FMUs' ARM binary (FMI 2.0 names no ARM platform; the layout neither); FMI 3.0 FMUs
under their platform tuples (``x86_64-linux``, ``x86_64-windows``, ``aarch64-linux``). FMPy's validator
checks FMI 1.0 and 2.0 entries of the layout's platforms only and passes over the others (counting them):
:func:`validate_entries` applies its per-FMU check to every entry.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import shutil
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OrchestratorError
from ..interface import fmu_interface

__all__ = [
    "IMPORTER",
    "MAX_CSV_BYTES",
    "MAX_VARIABLES",
    "MODELS",
    "STOP",
    "TOOL",
    "CrossCheckEntry",
    "CrossCheckError",
    "CrossCheckFolder",
    "CrossCheckModel",
    "validate_entries",
    "write_cross_check",
]

#: the exporting tool's folder name in the layout
TOOL = "softarm"
#: the importing tool of ``results/``
IMPORTER = "FMPy"
#: length of the closed loop the references come from [s]: the controller's input file of 2001 rows of 15
#: columns is about 0.6 MB, within the layout's 1 MB per file
STOP = 2.0
#: the layout's limits: a CSV file (and any other file beside an FMU) at most 1 MB, an FMU 10 MB
MAX_CSV_BYTES = 1_000_000
MAX_FMU_BYTES = 10_000_000
#: the rules' recommended number of variables of a reference result
MAX_VARIABLES = 10
#: the relative tolerance of the references' options: the tolerance an importer integrating the plant's
#: Model Exchange interface should use (FMPy's CVODE at 1e-6 stays within 1.2e-4 rad of the reference)
REL_TOL = 1e-6
#: the platform folders of each FMI version: the folder of ``binaries/`` in the FMU -> the layout's name
PLATFORM_FOLDERS = {
    "2.0": {"linux64": "linux64", "win64": "win64", "aarch64-linux": "aarch64-linux"},
    "3.0": {
        "x86_64-linux": "x86_64-linux",
        "x86_64-windows": "x86_64-windows",
        "aarch64-linux": "aarch64-linux",
    },
}
#: the platform folders of this machine's binaries by (system, machine), per FMI version
THIS_MACHINE = {
    ("Linux", "x86_64"): {"2.0": "linux64", "3.0": "x86_64-linux"},
    ("Linux", "amd64"): {"2.0": "linux64", "3.0": "x86_64-linux"},
    ("Windows", "amd64"): {"2.0": "win64", "3.0": "x86_64-windows"},
    ("Windows", "x86_64"): {"2.0": "win64", "3.0": "x86_64-windows"},
    ("Linux", "aarch64"): {"3.0": "aarch64-linux"},
    ("Linux", "arm64"): {"3.0": "aarch64-linux"},
}
#: the FMU file of each FMI version, from the Python FMU class name
FMU_FILES = {"2.0": "{}Native.fmu", "3.0": "{}Native3.fmu"}


class CrossCheckError(OrchestratorError):
    """The cross-check folder cannot be written (the message names the file or folder and the limit)."""


@dataclass(frozen=True)
class CrossCheckModel:
    """One native FMU of the cross-check and where its signals come from in the closed loop.

    Attributes
    ----------
    class_name
        The Python FMU class (``SoftArmPlant``); the FMU is ``<class_name>Native.fmu``
        (FMI 3.0: ``...Native3.fmu``).
    instance
        Its instance in the run the references come from (``plant``).
    reference
        The output variables of ``_ref.csv`` (at most :data:`MAX_VARIABLES`).
    after_step
        Whether the master records it after its ``doStep(t_k)`` (the controller: its row at t_k holds the
        outputs it computed from its inputs at t_k, which a host reads at the next communication point
        t_k+1; at t_0, after initialisation, it already gives what its first step gives).
    held_inputs
        Whether its inputs are held over each step (the plant's pressures, the controller's output P_k
        over [t_k, t_k+1)): ``_in.csv`` then has two rows at each t_k, the value before and after, so that
        an importer interpolating linearly (Model Exchange) sees the steps the closed loop applied.
    """

    class_name: str
    instance: str
    reference: tuple[str, ...]
    after_step: bool = False
    held_inputs: bool = False


#: the plant's reference is its state: its other outputs (S, tau) depend directly on the pressures, and the
#: closed loop reads them at t_0 before the controller's first output (a host playing ``_in.csv`` sets P_0)
MODELS = (
    CrossCheckModel("SoftArmPlant", "plant", ("q1", "q2", "q1dot", "q2dot"), held_inputs=True),
    CrossCheckModel(
        "SoftArmController",
        "controller",
        ("P1a", "P1b", "P2a", "P2b", "q1d", "q2d", "Sd1", "Sd2", "S1hat", "S2hat"),
        after_step=True,
    ),
    CrossCheckModel("TorquePulse", "pulse", ("tau1", "tau2")),
)


@dataclass(frozen=True)
class CrossCheckEntry:
    """One FMU folder of the layout and, when it was run here, its result.

    Attributes
    ----------
    fmi_version, fmi_type, platform
        ``"2.0"`` or ``"3.0"``; ``"cs"`` or ``"me"``; the platform folder.
    model
        The model folder's name (the FMU's file stem, ``SoftArmPlantNative``).
    folder
        The FMU folder.
    result
        ``"passed"`` or ``"failed"`` when the importer ran it on this machine, else None (another
        platform's binary).
    problem
        Why it failed (FMPy's sentence), or None.
    """

    fmi_version: str
    fmi_type: str
    platform: str
    model: str
    folder: Path
    result: str | None = None
    problem: str | None = None

    @property
    def label(self) -> str:
        return f"{self.fmi_version}/{self.fmi_type}/{self.platform}/{self.model}"


@dataclass(frozen=True)
class CrossCheckFolder:
    """What :func:`write_cross_check` wrote: the folder, its entries, the importer and its version."""

    path: Path
    entries: tuple[CrossCheckEntry, ...]
    importer: str
    importer_version: str

    @property
    def failed(self) -> list[CrossCheckEntry]:
        return [e for e in self.entries if e.result == "failed"]


@dataclass(frozen=True)
class _Signals:
    """The files of one model: ``_in.csv`` (None without inputs) and ``_ref.csv`` as arrays, column 0 time."""

    inputs: tuple[str, ...]
    in_table: np.ndarray | None
    reference: tuple[str, ...]
    ref_table: np.ndarray


def write_cross_check(
    out: Path,
    fmu_dir: Path | None = None,
    *,
    stop: float = STOP,
    echo: Callable[[str], None] | None = None,
) -> CrossCheckFolder:
    """Write the cross-check vendor folder of the native FMUs into ``out`` (a new or empty folder).

    Parameters
    ----------
    out
        The folder to write; it must not exist or be empty. Written beside it first and renamed into
        place when complete, so that an interrupted run leaves no half folder.
    fmu_dir
        Where the native FMUs are (built there first when missing or older than their sources); default
        :func:`softarm.fmus.build.default_fmu_dir`.
    stop
        Length of the closed loop the references come from [s], in (0, :data:`STOP`] (longer runs make
        CSV files beyond the layout's 1 MB).
    echo
        Called with one line per result as it is known.

    Returns
    -------
    CrossCheckFolder

    Raises
    ------
    CrossCheckError
        ``out`` is not empty, ``stop`` is out of range, an FMU is missing or a file breaks the layout's
        size limits.
    """
    import fmpy

    from ...fmus.build import default_fmu_dir

    out = Path(out)
    if isinstance(stop, bool) or not (isinstance(stop, int | float) and 0.0 < stop <= STOP):
        raise CrossCheckError(f"stop = {stop!r} s is not allowed: it must lie in (0, {STOP:g}] s")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CrossCheckError(f"{out}: exists and is not an empty folder (give a new one)")
    folder = default_fmu_dir() if fmu_dir is None else Path(fmu_dir)
    fmus, data = _closed_loop(folder, stop)
    echo = echo if echo is not None else (lambda line: None)

    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        entries = []
        for model in MODELS:
            for version in ("2.0", "3.0"):
                fmu = fmus[version][model.class_name]
                signals = _signals(model, fmu, data)
                for fmi_type, platform in _placements(fmu, version):
                    entry = _write_fmu_folder(staging, version, fmi_type, platform, fmu, signals, stop)
                    if platform == _this_platform(version):
                        entry = _import(staging, entry, signals, fmpy.__version__)
                        echo(f"{entry.result:6} {entry.label} ({IMPORTER} {fmpy.__version__})")
                    entries.append(entry)
        _write_readme(staging, entries, fmpy.__version__, stop)
        _check_sizes(staging)
        if out.exists():
            out.rmdir()  # empty: checked above
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    moved = tuple(dataclasses.replace(e, folder=out / e.folder.relative_to(staging)) for e in entries)
    return CrossCheckFolder(out, moved, IMPORTER, fmpy.__version__)


def validate_entries(path: Path) -> list[str]:
    """FMPy's per-FMU check (``validate_test_fmu``) on every FMU folder of ``path``, also those its
    ``validate_repo`` passes over (FMI 3.0, ``aarch64-linux``); its list of problems (empty: none)."""
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    problems = []
    for fmu in sorted(Path(path, "fmus").glob("*/*/*/*/*/*/*.fmu")):
        problems += validate_test_fmu(str(fmu.parent))
    return problems


# --------------------------------------------------------------------------------- the closed loop
def _closed_loop(folder: Path, stop: float) -> tuple[dict[str, dict[str, Path]], dict[str, np.ndarray]]:
    """The native FMUs of each FMI version by class name, and the recorded columns (``"time"``,
    ``"plant.q1"`` ...) of the default study's loop and of the pulse alone, each FMU at its start values."""
    from ..master import simulate
    from ..system import Component, System, apply_overrides
    from .native import use_native
    from .runs import load_scenario

    system, _ = load_scenario("default", folder)
    # a cross-check importer sets no parameters: every FMU at its own start values
    system = dataclasses.replace(
        system, components=tuple(dataclasses.replace(c, parameters={}) for c in system.components)
    )
    system = use_native(apply_overrides(system, [f"experiment.stop={stop!r}"]), folder)
    fmu2 = {Path(c.fmu).stem.removesuffix("Native"): Path(c.fmu) for c in system.components}
    fmu2["TorquePulse"] = Path(fmu2["SoftArmPlant"]).with_name("TorquePulseNative.fmu")
    fmus = {"2.0": fmu2, "3.0": {}}
    for model in MODELS:
        fmu3 = fmu2[model.class_name].with_name(FMU_FILES["3.0"].format(model.class_name))
        fmus["3.0"][model.class_name] = fmu3
        for path in (fmu2[model.class_name], fmu3):
            if not path.is_file():
                raise CrossCheckError(f"{path}: missing (softarm build --native --out {folder} builds it)")
    loop = simulate(system, validate=False)
    # the pulse has no inputs: alone, on the same grid
    pulse = System(
        experiment=dataclasses.replace(system.experiment, order=None),
        components=(Component("pulse", fmu2["TorquePulse"]),),
        record=("pulse.*",),
    )
    alone = simulate(pulse, validate=False)
    data = {name: loop.data[:, j] for j, name in enumerate(loop.columns)}
    if not np.array_equal(alone.data[:, 0], loop.data[:, 0]):
        raise CrossCheckError("the pulse's run and the closed loop have different time grids")
    data.update({name: alone.data[:, j] for j, name in enumerate(alone.columns) if name != "time"})
    return fmus, data


def _signals(model: CrossCheckModel, fmu: Path, data: dict[str, np.ndarray]) -> _Signals:
    """The input and reference tables of ``model`` from the recorded columns (the FMU's own input names)."""
    described = fmu_interface(fmu)
    variables = described.variables.values()
    inputs = tuple(v.name for v in variables if v.causality == "input" and v.name not in described.clocks)
    t = data["time"]
    ref = np.column_stack([data[f"{model.instance}.{name}"] for name in model.reference])
    # after-step (the controller): row k is what a host reads at t_k+1; at t_0, after initialisation from
    # the inputs at t_0, the FMU gives what its step at t_0 computes, row 0
    if model.after_step:
        ref = np.vstack([ref[:1], ref[:-1]])
    in_table = None
    if inputs:
        u = np.column_stack([data[f"{model.instance}.{name}"] for name in inputs])
        times = t
        if model.held_inputs:  # (t_0, u_0), (t_1, u_0), (t_1, u_1), ..., (t_N, u_N-1), (t_N, u_N)
            times = np.concatenate([t[:1], np.repeat(t[1:], 2)])
            u = np.vstack([u[:1], np.stack([u[:-1], u[1:]], axis=1).reshape(-1, u.shape[1])])
        in_table = np.column_stack([times, u])
    return _Signals(inputs, in_table, model.reference, np.column_stack([t, ref]))


# --------------------------------------------------------------------------------- the layout
def _placements(fmu: Path, version: str) -> list[tuple[str, str]]:
    """``(cs|me, platform folder)`` of each interface the FMU offers and each binary it carries."""
    described = fmu_interface(fmu)
    with zipfile.ZipFile(fmu) as archive:
        binaries = {
            n.split("/")[1] for n in archive.namelist() if n.startswith("binaries/") and n.count("/") > 1
        }
    platforms = [name for binary, name in PLATFORM_FOLDERS[version].items() if binary in binaries]
    types = [t for t, part in (("cs", described.co_simulation), ("me", described.model_exchange)) if part]
    return [(t, p) for t in types for p in platforms]


def _this_platform(version: str) -> str | None:
    """The platform folder whose binaries FMPy runs on this machine, or None (an FMI 2.0 FMU on ARM: FMPy
    0.3 loads FMI 2.0 binaries from ``linux64`` on any Linux machine, so no FMI 2.0 import runs there)."""
    import platform

    import fmpy

    key = (platform.system(), platform.machine().lower())
    ours = THIS_MACHINE.get(key, {}).get(version)
    theirs = fmpy.platform if version == "2.0" else fmpy.platform_tuple
    return ours if ours == theirs else None


def _write_fmu_folder(
    root: Path, version: str, fmi_type: str, platform: str, fmu: Path, signals: _Signals, stop: float
) -> CrossCheckEntry:
    from ..provenance import softarm_version

    model = fmu.stem
    folder = root / "fmus" / version / fmi_type / platform / TOOL / softarm_version() / model
    folder.mkdir(parents=True)
    shutil.copyfile(fmu, folder / fmu.name)
    step = float(signals.ref_table[1, 0] - signals.ref_table[0, 0])
    options = {"StartTime": 0.0, "StopTime": stop, "StepSize": step, "RelTol": REL_TOL}
    (folder / f"{model}_ref.opt").write_text(
        "".join(f"{key}, {value!r}\n" for key, value in options.items()), encoding="utf-8"
    )
    _write_csv(folder / f"{model}_ref.csv", ("time", *signals.reference), signals.ref_table)
    if signals.in_table is not None:
        _write_csv(folder / f"{model}_in.csv", ("time", *signals.inputs), signals.in_table)
    return CrossCheckEntry(version, fmi_type, platform, model, folder)


def _write_csv(path: Path, names: tuple[str, ...], table: np.ndarray) -> None:
    """A CSV of the cross-check rules: quoted names, then numbers as C literals (17 digits: exact)."""
    header = ",".join(f'"{name}"' for name in names)
    np.savetxt(path, table, fmt="%.17g", delimiter=",", header=header, comments="")


# --------------------------------------------------------------------------------- the importer
def _import(root: Path, entry: CrossCheckEntry, signals: _Signals, version: str) -> CrossCheckEntry:
    """FMPy runs the entry's FMU alone from its ``_in.csv``; ``passed`` when ``validate_result`` finds
    no problem against ``_ref.csv``. Writes the result folder and returns the entry with its result."""
    import fmpy
    from fmpy.cross_check import validate_result
    from fmpy.util import read_csv, read_ref_opt_file

    from ..provenance import softarm_version

    model, folder = entry.model, entry.folder
    options = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    reference = read_csv(str(folder / f"{model}_ref.csv"))
    inputs = read_csv(str(folder / f"{model}_in.csv")) if signals.in_table is not None else None
    interface = "ModelExchange" if entry.fmi_type == "me" else "CoSimulation"
    said = io.StringIO()  # FMPy prints its warnings (an FMI 3.0 clock without input signal): kept
    try:
        with contextlib.redirect_stdout(said):
            result = fmpy.simulate_fmu(
                str(folder / f"{model}.fmu"),
                fmi_type=interface,
                start_time=options["StartTime"],
                stop_time=options["StopTime"],
                step_size=options["StepSize"] if interface == "CoSimulation" else None,
                output_interval=options["StepSize"],
                relative_tolerance=options["RelTol"],
                input=inputs,
                output=list(reference.dtype.names[1:]),
                validate=False,
            )
        with warnings.catch_warnings():  # FMPy 0.3 imports SciPy's deprecated scipy.ndimage.filters
            warnings.simplefilter("ignore", DeprecationWarning)
            problem = validate_result(
                result=result, reference=reference, t_start=options["StartTime"], t_stop=options["StopTime"]
            )
    except Exception as exc:  # the importer's verdict: any failure of the FMU or of FMPy is a failed import
        result, problem = None, f"{type(exc).__name__}: {exc}"
    verdict = "passed" if problem is None else "failed"
    where = root / "results" / entry.fmi_version / entry.fmi_type / entry.platform / IMPORTER / version / TOOL
    target = where / softarm_version() / model
    target.mkdir(parents=True)
    (target / verdict).write_text("", encoding="utf-8")
    if result is not None:
        table = np.column_stack([result[name] for name in result.dtype.names]).astype(float)
        _write_csv(target / f"{model}_out.csv", result.dtype.names, table)
    text = _result_readme(
        entry, interface, options, verdict, problem, said.getvalue().strip(), inputs is not None
    )
    (target / "ReadMe.md").write_text(text, encoding="utf-8")
    return dataclasses.replace(entry, result=verdict, problem=problem)


def _result_readme(
    entry: CrossCheckEntry,
    interface: str,
    options: dict,
    verdict: str,
    problem: str | None,
    said: str,
    has_inputs: bool,
) -> str:
    import platform

    import fmpy

    lines = [
        f"# {entry.model}.fmu imported by FMPy {fmpy.__version__}",
        "",
        f"Written by `softarm cross-check` on {platform.system()} {platform.machine()}, Python "
        f"{sys.version.split()[0]}: `fmpy.simulate_fmu` ran the FMU's {interface} interface alone"
        + (f" from `{entry.model}_in.csv`" if has_inputs else " (it has no inputs)")
        + f" from {options['StartTime']:g} s to {options['StopTime']:g} s"
        + (
            f", communication step {options['StepSize']:g} s"
            if interface == "CoSimulation"
            else f", CVODE at relative tolerance {options['RelTol']:g}, "
            f"output every {options['StepSize']:g} s"
        )
        + f"; its output is `{entry.model}_out.csv`.",
        "",
        f"Result: **{verdict}**: `fmpy.cross_check.validate_result` against `{entry.model}_ref.csv` "
        + ("found no problem." if problem is None else f"says: {problem}"),
        "",
    ]
    if said:
        lines += ["FMPy printed:", "", *(f"    {line}" for line in said.splitlines()), ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------- checks, README
def _check_sizes(root: Path) -> None:
    """Every file within the layout's limits (1 MB; an FMU 10 MB), else :class:`CrossCheckError`."""
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        limit = MAX_FMU_BYTES if path.suffix == ".fmu" else MAX_CSV_BYTES
        size = path.stat().st_size
        if size > limit:
            raise CrossCheckError(
                f"{path.relative_to(root)}: {size} bytes, more than the cross-check's {limit} "
                "(a shorter stop makes smaller files)"
            )


def _write_readme(root: Path, entries: list[CrossCheckEntry], version: str, stop: float) -> None:
    from ..provenance import softarm_version

    ran = [e for e in entries if e.result is not None]
    not_run = sorted({(e.fmi_version, e.platform) for e in entries if e.result is None})
    lines = [
        f"# softarm {softarm_version()}: FMI cross-check folder of the native FMUs",
        "",
        "Written by `softarm cross-check`. The layout of the FMI cross-check (rules 4.1):",
        "",
        f"- `fmus/<FMI version>/<cs|me>/<platform>/{TOOL}/{softarm_version()}/<model>/`: the FMU, "
        "`<model>_ref.csv` (reference result), `<model>_ref.opt` (its options), `<model>_in.csv` "
        "(input signals, for the plant and the controller);",
        f"- `results/<FMI version>/<cs|me>/<platform>/{IMPORTER}/{version}/{TOOL}/"
        f"{softarm_version()}/<model>/`: "
        "the file `passed` or `failed`, `<model>_out.csv` and a `ReadMe.md` saying how it ran.",
        "",
        "Models: SoftArmPlantNative (co-simulation and model exchange), SoftArmControllerNative and "
        "TorquePulseNative (co-simulation); FMI 3.0: the same models, `...Native3`. Platforms: FMI 2.0 "
        "`linux64`, `win64` and `aarch64-linux` (the binary's folder: FMI 2.0 and the cross-check name no "
        "ARM platform), FMI 3.0 `x86_64-linux`, `x86_64-windows`, `aarch64-linux`.",
        "",
        "The references: the default study's closed loop (controller, then plant, 1 ms steps) over "
        f"{stop:g} s, "
        "run by softarm's master with these FMUs, each at its own start values (the arm starts at rest). "
        "Each FMU's inputs in that run are its `_in.csv`: the FMU alone, driven by them, gives its "
        "reference back. The plant's pressures are held over each step, so its `_in.csv` has two rows at "
        "each step time (the value before and after). The plant's reference holds its state (its "
        "stiffness and torques depend on the pressures directly); TorquePulse at its start values gives "
        "zero torque.",
        "",
        f"Results here: {IMPORTER} {version} on this machine's platform, {len(ran)} imports, "
        f"{sum(e.result == 'passed' for e in ran)} passed."
        + (
            " No importer ran the other platforms' binaries here: "
            + ", ".join(f"FMI {v} {p}" for v, p in not_run)
            + "."
            if not_run
            else ""
        ),
        "",
        "Check the folder: `python -m fmpy.cross_check.validate_vendor_repo .` (it checks the FMI 2.0 "
        "entries of the layout's platforms and counts the others without checking them).",
        "",
    ]
    (root / "README.md").write_text("\n".join(lines), encoding="utf-8")
