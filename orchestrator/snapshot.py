"""Snapshots of a run: every FMU's serialized state and the master's, saved at a communication point.

A snapshot taken at ``t_K = start + K * step`` holds what the run needs to go on from step K exactly as
it would have without the cut: each instance's FMU state (``fmi2SerializeFMUstate`` /
``fmi3SerializeFMUState`` of the state after its step to t_K), the master's exchange values (every
output read, ``y``, and every connected input as last set, ``u``), its conversions, the recorder's
position (the step K and the rows recorded before it), those rows themselves (a continued run's table
starts with them: it is the uninterrupted run's whole table), the system description it ran, each
FMU's identity (GUID or instantiation token, and the sha256 of the ``.fmu`` file) and the softarm
version.

The file (format :data:`FORMAT_VERSION`, docs/guide/snapshots.md) is a ZIP archive:

* ``snapshot.json``: everything but the FMU states, as JSON (floats written with ``repr``, so they read
  back bit for bit);
* ``fmu-states/<instance>.fmustate``: the bytes each FMU serialized, as they are (what fmusim's
  ``--initial-fmu-state-file`` reads for an FMU of the same file);
* ``rows.npy``: the rows recorded before step K, float64, shape (rows, columns) (``numpy.save``; the
  columns' names are in ``snapshot.json``);
* ``snapshot.sha256``: the sha256 of ``snapshot.json``, which holds the sha256 of every state file and
  of ``rows.npy``.

Format versions: a member or entry that a reader needs and an older file lacks bumps
:data:`FORMAT_VERSION`; an entry an older reader may ignore does not. Version 1 had no ``rows.npy``: a
run continued from such a file could not give the rows before its time, so it is refused (take the
snapshot again).

:func:`read_snapshot` refuses a file that is cut or altered; :func:`check_snapshot` one of other FMUs,
of another system or of another softarm version, and a change that FMI does not allow after
initialisation. Each refusal is one line (:class:`SnapshotError`).
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import math
import os
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import OrchestratorError
from .system import Experiment, System, Value, system_to_dict

if TYPE_CHECKING:  # numpy is imported where rows are read or written: `softarm --help` imports none of it
    import numpy as np

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SNAPSHOT_PATTERN",
    "SUFFIX",
    "ComponentState",
    "Snapshot",
    "SnapshotError",
    "check_snapshot",
    "check_snapshot_times",
    "held_input",
    "held_input_overrides",
    "held_inputs",
    "read_snapshot",
    "snapshot_name",
    "snapshot_steps",
    "why_not_changeable",
    "why_not_serializable",
]

#: the format's name and version (``snapshot.json``'s ``format`` and ``format_version``)
FORMAT = "softarm-snapshot"
FORMAT_VERSION = 2
#: a snapshot file's suffix
SUFFIX = ".snapshot"
MANIFEST = "snapshot.json"
CHECKSUM = "snapshot.sha256"
STATE_FOLDER = "fmu-states"
ROWS_MEMBER = "rows.npy"
_DATE = (1980, 1, 1, 0, 0, 0)  # every member's date: the same run writes the same bytes
_GRID_RTOL = 1e-9  # a snapshot time may differ from t0 + k h by this much (relative to the span)
#: what may change after initialisation, in the refusals
_ALLOWED = (
    "after initialisation FMI lets a run change only tunable parameters and inputs that no connection "
    "drives, and the experiment's stop"
)


class SnapshotError(OrchestratorError):
    """A snapshot cannot be taken, read or continued: one line saying why (nothing has run)."""


@dataclass(frozen=True)
class ComponentState:
    """One instance's part of a snapshot.

    Attributes
    ----------
    instance
        The instance name.
    fmu
        Its FMU file as the system named it.
    fmi_version
        ``"2.0"`` or ``"3.0"``.
    token
        The FMU's GUID (FMI 2.0) or instantiation token (FMI 3.0).
    sha256
        The sha256 of the ``.fmu`` file.
    state
        The bytes the FMU serialized.
    host
        What the master's slave keeps beside the FMU's state (FMI 3.0: its mode and the next event
        time the FMU announced; model exchange, under ``"model_exchange"``: its integration's record,
        :meth:`~orchestrator.model_exchange.ModelExchange.host_record`), as JSON values; empty when it
        keeps nothing.
    """

    instance: str
    fmu: str
    fmi_version: str
    token: str
    sha256: str
    state: bytes = field(repr=False)
    host: Mapping[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Snapshot:
    """A run saved at ``t_K`` (see the module docstring).

    Attributes
    ----------
    time
        ``t_K`` [s].
    step
        K: the steps before it were made; the run goes on with step K.
    rows
        The rows the run recorded before step K (the continued run's first stepped row is row ``rows``
        of the uninterrupted run).
    system
        The system description that ran (:func:`~orchestrator.system.system_to_dict`).
    version
        The softarm version that took it.
    components
        Every instance's FMU identity and state, in execution order.
    outputs, inputs
        The master's exchange arrays at t_K (every output read, every connected input as last set).
    output_names, input_names
        Whose value each entry of ``outputs`` and ``inputs`` is (``instance.FMU variable name``): a run
        that records less reads fewer outputs, and takes its values by name.
    conversions
        The run's unit conversions (:attr:`orchestrator.plan.Plan.conversions`).
    columns
        The names of the columns the run recorded (``"time"`` first).
    table
        Those ``rows`` rows, float64, shape (rows, len(columns)): a continued run's table starts with
        them (its columns taken by name).
    path
        The file it was read from or written to (None: in memory only).
    """

    time: float
    step: int
    rows: int
    system: Mapping[str, Any] = field(repr=False)
    version: str
    components: tuple[ComponentState, ...] = field(repr=False)
    outputs: tuple[float, ...] = field(repr=False)
    inputs: tuple[float, ...] = field(repr=False)
    conversions: tuple[Mapping[str, Any], ...] = field(default=(), repr=False)
    output_names: tuple[str, ...] = field(default=(), repr=False)
    input_names: tuple[str, ...] = field(default=(), repr=False)
    columns: tuple[str, ...] = field(default=(), repr=False)
    table: np.ndarray = field(default_factory=lambda: _no_rows(), repr=False, compare=False)
    path: Path | None = None

    def component(self, instance: str) -> ComponentState:
        """The part of ``instance``."""
        for c in self.components:
            if c.instance == instance:
                return c
        raise SnapshotError(f"{self.name}: no state of instance {instance!r}")

    @property
    def name(self) -> str:
        """How the messages name it: its file, else ``snapshot at t = T s``."""
        return str(self.path) if self.path is not None else f"snapshot at t = {self.time!r} s"

    def manifest(self) -> dict[str, Any]:
        """``snapshot.json``'s content."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "softarm": self.version,
            "time": self.time,
            "step": self.step,
            "rows": self.rows,
            "system": dict(self.system),
            "components": [
                {
                    "instance": c.instance,
                    "fmu": c.fmu,
                    "fmi_version": c.fmi_version,
                    "token": c.token,
                    "sha256": c.sha256,
                    "state": _state_member(c.instance),
                    "state_bytes": len(c.state),
                    "state_sha256": hashlib.sha256(c.state).hexdigest(),
                    "host": dict(c.host),
                }
                for c in self.components
            ],
            "master": {
                "outputs": list(self.outputs),
                "inputs": list(self.inputs),
                "output_names": list(self.output_names),
                "input_names": list(self.input_names),
                "conversions": [dict(c) for c in self.conversions],
            },
            "table": {
                "member": ROWS_MEMBER,
                "columns": list(self.columns),
                "shape": list(self.table.shape),
                "sha256": hashlib.sha256(_rows_bytes(self.table)).hexdigest(),
            },
        }

    def to_bytes(self) -> bytes:
        """The file's bytes (the same snapshot gives the same bytes)."""
        manifest = json.dumps(self.manifest(), indent=1, sort_keys=True).encode("utf-8")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            _add(archive, MANIFEST, manifest)
            _add(archive, CHECKSUM, (hashlib.sha256(manifest).hexdigest() + "\n").encode("ascii"))
            for c in self.components:
                _add(archive, _state_member(c.instance), c.state)
            # stored, not deflated: doubles hardly compress, and a sweep's samples read it again
            _add(archive, ROWS_MEMBER, _rows_bytes(self.table), zipfile.ZIP_STORED)
        return buffer.getvalue()

    def write(self, path: str | Path) -> Path:
        """Write the file at ``path`` (whole or not at all: a temporary file, fsynced, then renamed)."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(self.to_bytes())
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path


def _no_rows() -> np.ndarray:
    """An empty table of rows (a snapshot made in memory before any row)."""
    import numpy as np

    return np.empty((0, 0))


def _rows_bytes(table: np.ndarray) -> bytes:
    """The ``.npy`` bytes of ``table`` (float64, C order: the same rows give the same bytes)."""
    import numpy as np

    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(table, dtype=np.float64), allow_pickle=False)
    return buffer.getvalue()


def _read_rows(archive: zipfile.ZipFile, entry: Mapping[str, Any], rows: int, label: str) -> np.ndarray:
    """The rows of ``rows.npy``, checked against ``snapshot.json``'s ``table`` entry."""
    member = str(entry["member"])
    if member not in archive.namelist():
        raise SnapshotError(f"{label}: the recorded rows ({member}) are missing")
    data = _member(archive, member, label)
    if hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise SnapshotError(f"{label}: altered since it was written ({member} does not match its sha256)")
    import numpy as np

    table = np.load(io.BytesIO(data), allow_pickle=False)
    shape = (rows, len(entry["columns"]))
    if table.dtype != np.float64 or table.shape != shape or list(entry["shape"]) != list(shape):
        raise SnapshotError(
            f"{label}: {member} holds {table.dtype} rows of shape {table.shape}, not the {shape[0]} "
            f"float64 rows of {shape[1]} columns that {MANIFEST} announces"
        )
    return table


def _state_member(instance: str) -> str:
    return f"{STATE_FOLDER}/{instance}.fmustate"


def _add(archive: zipfile.ZipFile, name: str, data: bytes, compression: int = zipfile.ZIP_DEFLATED) -> None:
    info = zipfile.ZipInfo(name, date_time=_DATE)
    info.compress_type = compression
    info.external_attr = 0o644 << 16
    archive.writestr(info, data)


def snapshot_name(time: float) -> str:
    """The file name of the snapshot at ``time`` in a run's folder: ``snapshot-t<time>.snapshot``."""
    return f"snapshot-t{time:.10g}{SUFFIX}"


#: the pattern of :func:`snapshot_name` (the files a run's folder may hold)
SNAPSHOT_PATTERN = f"snapshot-t*{SUFFIX}"


def snapshot_steps(experiment: Experiment, times: Sequence[float]) -> tuple[int, ...]:
    """The steps K of the snapshot times ``times`` (each ``start + K * step`` with ``0 < K < N``),
    ascending, each once.

    Raises
    ------
    SnapshotError
        A time that is not a finite communication point strictly inside the run.
    """
    n, t0, h = experiment.n_steps, experiment.start, experiment.step
    steps: set[int] = set()
    for t in times:
        if not isinstance(t, int | float) or isinstance(t, bool) or not math.isfinite(t):
            raise SnapshotError(f"snapshot time {t!r} is not a number of seconds")
        k = round((t - t0) / h)
        if abs(t0 + k * h - t) > _GRID_RTOL * max(abs(experiment.stop - t0), h):
            raise SnapshotError(
                f"snapshot time {t!r} s is not a communication point: the run's points are "
                f"{t0!r} + k * {h!r} s"
            )
        if not 0 < k < n:
            raise SnapshotError(
                f"snapshot time {t!r} s is outside the run: it must be after the start ({t0!r} s) and "
                f"before the stop ({experiment.stop!r} s)"
            )
        steps.add(k)
    return tuple(sorted(steps))


def check_snapshot_times(system: System, times: Sequence[float]) -> tuple[int, ...]:
    """Before a run: the steps of ``times`` (:func:`snapshot_steps`), and that every component's state
    can be saved (an FMU that declares ``canSerializeFMUstate`` in the interface it runs as: a
    co-simulation FMU, or a model-exchange FMU, whose slave's own state the snapshot keeps beside it).

    Raises
    ------
    SnapshotError
        A time off the grid or outside the run; a component without an FMU, or whose FMU cannot
        serialize its state in the interface it runs as.
    """
    from .interface import fmu_interface
    from .model_exchange import run_as

    steps = snapshot_steps(system.experiment, times)
    for comp in system.components:
        if comp.fmu is None:
            raise SnapshotError(f"{comp.name}: no FMU, so no FMU state for a snapshot")
        interface = fmu_interface(comp.fmu)
        why = why_not_serializable(comp.fmu, interface, run_as(comp, interface))
        if why is not None:
            raise SnapshotError(f"{comp.name}: {why}")
    return steps


def why_not_serializable(fmu: str | Path, interface: Any, kind: str) -> str | None:
    """Why the FMU ``fmu`` (its :class:`~orchestrator.interface.FMUInterface`) run as ``kind``
    (``"co-simulation"`` or ``"model-exchange"``) cannot serialize its state; None if it can."""
    element = interface.model_exchange if kind == "model-exchange" else interface.co_simulation
    if element is None or not element.can_serialize_fmu_state:
        where = "ModelExchange" if kind == "model-exchange" else "CoSimulation"
        return (
            f"{fmu} cannot serialize its FMU state as {kind.replace('-', ' ')} (canSerializeFMUstate is "
            f"not true in its modelDescription.xml's {where} element), which a snapshot needs"
        )
    return None


# --------------------------------------------------------------------------------------- reading
def read_snapshot(source: str | Path | bytes, name: str | None = None) -> Snapshot:
    """The snapshot in the file ``source`` (or its bytes), checked whole.

    Raises
    ------
    SnapshotError
        The file cannot be read, is not a snapshot, is cut short or was altered since it was written
        (the sha256 of ``snapshot.json``, of every FMU state and of the recorded rows are checked), or is
        of another format (version 1 included, which lacks the recorded rows).
    OSError
        The file cannot be opened.
    """
    path = None if isinstance(source, bytes | bytearray) else Path(source)
    label = name or (str(path) if path is not None else "snapshot")
    data = bytes(source) if path is None else path.read_bytes()  # type: ignore[arg-type]  # bytes here
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise SnapshotError(
            f"{label}: not a complete softarm snapshot (cut short, or not a snapshot file: no ZIP "
            "directory at its end)"
        ) from None
    with archive:
        names = set(archive.namelist())
        missing = [m for m in (MANIFEST, CHECKSUM) if m not in names]
        if missing:
            raise SnapshotError(f"{label}: not a softarm snapshot ({' and '.join(missing)} missing)")
        manifest_bytes = _member(archive, MANIFEST, label)
        checksum = _member(archive, CHECKSUM, label).decode("ascii", errors="replace").strip()
        if hashlib.sha256(manifest_bytes).hexdigest() != checksum:
            raise SnapshotError(
                f"{label}: altered since it was written (the sha256 of {MANIFEST} is not the one in "
                f"{CHECKSUM})"
            )
        try:
            manifest = json.loads(manifest_bytes)
        except ValueError as exc:
            raise SnapshotError(f"{label}: {MANIFEST} is not JSON ({exc})") from None
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise SnapshotError(f"{label}: not a softarm snapshot ({MANIFEST} has no format {FORMAT!r})")
        version = manifest.get("format_version")
        if version == 1:
            raise SnapshotError(
                f"{label}: snapshot format version 1, which lacks the rows recorded before its time (a "
                f"continued run starts with them); this softarm reads version {FORMAT_VERSION}: take the "
                "snapshot again"
            )
        if version != FORMAT_VERSION:
            raise SnapshotError(
                f"{label}: snapshot format version {version!r}; this softarm reads version {FORMAT_VERSION}"
            )
        try:
            components = []
            for c in manifest["components"]:
                state = _member(archive, c["state"], label) if c["state"] in names else None
                if state is None or len(state) != c["state_bytes"]:
                    raise SnapshotError(f"{label}: the FMU state of {c['instance']} is missing or cut short")
                if hashlib.sha256(state).hexdigest() != c["state_sha256"]:
                    raise SnapshotError(
                        f"{label}: altered since it was written (the FMU state of {c['instance']} does "
                        "not match its sha256)"
                    )
                components.append(
                    ComponentState(
                        str(c["instance"]),
                        str(c["fmu"]),
                        str(c["fmi_version"]),
                        str(c["token"]),
                        str(c["sha256"]),
                        state,
                        dict(c.get("host") or {}),
                    )
                )
            master = manifest["master"]
            entry = manifest["table"]
            table = _read_rows(archive, entry, int(manifest["rows"]), label)
            return Snapshot(
                time=float(manifest["time"]),
                step=int(manifest["step"]),
                rows=int(manifest["rows"]),
                system=manifest["system"],
                version=str(manifest["softarm"]),
                components=tuple(components),
                outputs=tuple(float(v) for v in master["outputs"]),
                inputs=tuple(float(v) for v in master["inputs"]),
                output_names=tuple(str(v) for v in master["output_names"]),
                input_names=tuple(str(v) for v in master["input_names"]),
                conversions=tuple(master["conversions"]),
                columns=tuple(str(v) for v in entry["columns"]),
                table=table,
                path=path,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SnapshotError(f"{label}: {MANIFEST} lacks or mangles {exc}") from None


def _member(archive: zipfile.ZipFile, member: str, label: str) -> bytes:
    """A member's bytes; SnapshotError if its compressed data or CRC is damaged."""
    try:
        return archive.read(member)
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise SnapshotError(f"{label}: altered or damaged ({member}: {exc})") from None


# ------------------------------------------------------------------------------------- checking
def check_snapshot(snapshot: Snapshot, system: System) -> dict[str, dict[str, Value]]:
    """Refuse to continue ``snapshot`` as ``system`` unless it is the system, FMUs and softarm version
    the snapshot was taken with, changed only where FMI allows it after initialisation.

    Returns
    -------
    dict
        ``{instance: {FMU variable name: value}}``: the tunable parameters and unconnected inputs that
        ``system`` sets otherwise than the snapshot's system (set after the state is restored).

    Raises
    ------
    SnapshotError
        One line: another softarm version, another set of instances, an FMU of another GUID or file, a
        system that differs elsewhere than allowed, a stop not after the snapshot.
    """
    from .provenance import softarm_version

    here = softarm_version()
    if snapshot.version != here:
        raise SnapshotError(
            f"{snapshot.name}: taken by softarm {snapshot.version}, this is softarm {here}: a snapshot "
            "continues only in the version that took it"
        )
    _check_fmus(snapshot, system)
    return _changes(snapshot, system)


def held_input_overrides(
    system: System, overrides: Sequence[str]
) -> tuple[list[str], dict[str, dict[str, Value]]]:
    """Split ``instance.name=value`` overrides of a run that goes on from a snapshot: those that set an
    input no connection drives (a held input, e.g. a reference: FMI lets an input be set at any time;
    the run sets it once the snapshot's state is restored), and the others (parameters and the
    experiment, for the system description).

    Returns
    -------
    tuple
        The other overrides, and ``{instance: {FMU variable name: value}}`` of the inputs.

    Raises
    ------
    SnapshotError
        An override of an input that a connection drives (its value comes from its source).
    """
    from .system import parse_value

    rest: list[str] = []
    inputs: dict[str, dict[str, Value]] = {}
    for item in overrides:
        target, eq, raw = item.partition("=")
        name = target.strip()
        if eq and held_input(system, name, item):
            held = held_inputs(system, {name: parse_value(raw)})[1]
            for inst, values in held.items():
                inputs.setdefault(inst, {}).update(values)
        else:
            rest.append(item)
    return rest, inputs


def held_input(system: System, name: str, what: str | None = None) -> bool:
    """Whether ``instance.variable`` names an input of its FMU that no connection drives.

    Raises
    ------
    SnapshotError
        It names an input that a connection drives (``what``: how the message names it).
    """
    from .interface import fmu_interface

    inst, _, var_name = name.partition(".")
    comp = next((c for c in system.components if c.name == inst), None)
    if comp is None or comp.fmu is None or not Path(comp.fmu).is_file():
        return False
    var = fmu_interface(comp.fmu).variables.get(comp.fmu_name(var_name))
    if var is None or var.causality != "input":
        return False
    if any(c.target == inst and c.target_var == var_name for c in system.connections):
        raise SnapshotError(
            f"{what or name}: {name} is an input driven by a connection (its value comes from its "
            "source at every step)"
        )
    return True


def held_inputs(
    system: System, values: Mapping[str, Value]
) -> tuple[dict[str, Value], dict[str, dict[str, Value]]]:
    """Split ``{instance.name: value}``: the held inputs (:func:`held_input`), as ``{instance: {FMU
    variable name: value}}`` to set once a snapshot is restored, and the others, unchanged."""
    rest: dict[str, Value] = {}
    inputs: dict[str, dict[str, Value]] = {}
    for name, value in values.items():
        if held_input(system, name):
            inst, _, var_name = name.partition(".")
            inputs.setdefault(inst, {})[system.component(inst).fmu_name(var_name)] = value
        else:
            rest[name] = value
    return rest, inputs


def why_not_changeable(system: System, name: str) -> str | None:
    """Why ``instance.name`` (or ``experiment.KEY``) may not change in a run that goes on from a
    snapshot; None if it may (a tunable parameter, a held input, ``experiment.stop``)."""
    from .interface import fmu_interface

    inst, _, var_name = name.partition(".")
    if inst == "experiment":
        return None if var_name == "stop" else f"experiment.{var_name} cannot change: {_ALLOWED}"
    comp = next((c for c in system.components if c.name == inst), None)
    if comp is None or comp.fmu is None:
        return f"{name}: no such instance with an FMU"
    var = fmu_interface(comp.fmu).variables.get(comp.fmu_name(var_name))
    if var is None:
        return f"{name} is not a variable of {comp.fmu}"
    if var.causality == "parameter" and var.variability == "tunable":
        return None
    try:
        if held_input(system, name):
            return None
    except SnapshotError as exc:
        return str(exc)
    return f"{name} cannot change: it is a {var.variability} {var.causality}; {_ALLOWED}"


def fmu_sha256(path: str | Path) -> str:
    """The sha256 of an FMU file (computed once per file, size and modification time: a sweep's
    samples check the same files)."""
    stat = os.stat(path)
    return _sha256_of(str(path), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _sha256_of(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_fmus(snapshot: Snapshot, system: System) -> None:
    from .interface import fmu_interface

    theirs = [c.instance for c in snapshot.components]
    if sorted(theirs) != sorted(system.names):
        raise SnapshotError(
            f"{snapshot.name}: a snapshot of another system (instances {', '.join(sorted(theirs))}; "
            f"this system has {', '.join(sorted(system.names))})"
        )
    for comp in system.components:
        saved = snapshot.component(comp.name)
        if comp.fmu is None:
            raise SnapshotError(f"{snapshot.name}: components.{comp.name} has no FMU to restore the state in")
        if not Path(comp.fmu).is_file():
            raise SnapshotError(
                f"{snapshot.name}: {comp.name}'s FMU {comp.fmu} is not there; name the scenario whose FMUs "
                "to use (softarm run SCENARIO --from-snapshot FILE)"
            )
        token = fmu_interface(comp.fmu).guid
        if token != saved.token:
            word = "instantiation token" if saved.fmi_version.startswith("3") else "GUID"
            raise SnapshotError(
                f"{snapshot.name}: {comp.name} is another FMU ({comp.fmu} has {word} {token}, the "
                f"snapshot's FMU {saved.token})"
            )
        digest = fmu_sha256(comp.fmu)
        if digest != saved.sha256:
            raise SnapshotError(
                f"{snapshot.name}: {comp.name}'s FMU file is not the one the snapshot was taken with "
                f"({comp.fmu} has sha256 {digest[:16]}..., the snapshot's {saved.sha256[:16]}...)"
            )


def _changes(snapshot: Snapshot, system: System) -> dict[str, dict[str, Value]]:
    """What ``system`` changes against the snapshot's system; SnapshotError for what may not change."""
    from .interface import fmu_interface, typed_start

    name = snapshot.name
    mine, theirs = system_to_dict(system), dict(snapshot.system)
    exp, saved_exp = dict(mine["experiment"]), dict(theirs.get("experiment", {}))
    for key in sorted(set(exp) | set(saved_exp)):
        if key != "stop" and exp.get(key) != saved_exp.get(key):
            raise SnapshotError(
                f"{name}: experiment.{key} = {exp.get(key)!r} (the snapshot's: {saved_exp.get(key)!r}) "
                f"cannot change: {_ALLOWED}"
            )
    if system.experiment.n_steps <= snapshot.step:
        raise SnapshotError(
            f"{name}: experiment.stop = {system.experiment.stop!r} s is not after the snapshot's time "
            f"{snapshot.time!r} s"
        )
    for key in ("connections",):  # the record may differ: the master takes its values by name
        if mine.get(key) != theirs.get(key):
            raise SnapshotError(f"{name}: a snapshot of another system (its {key} differ from this system's)")
    driven = {(c.target, system.component(c.target).fmu_name(c.target_var)) for c in system.connections}
    changes: dict[str, dict[str, Value]] = {}
    for comp in system.components:
        entry, saved = mine["components"][comp.name], theirs["components"][comp.name]
        for key in ("rename", "interface", "solver"):
            if entry.get(key) != saved.get(key):
                raise SnapshotError(
                    f"{name}: components.{comp.name}.{key} differs from the snapshot's: {_ALLOWED}"
                )
        given, before = entry.get("parameters", {}), saved.get("parameters", {})
        variables = fmu_interface(comp.fmu).variables if comp.fmu is not None else {}
        for param in sorted(set(given) | set(before)):
            if param in given and param in before and _same(given[param], before[param]):
                continue
            fmu_name = comp.fmu_name(param)
            var = variables.get(fmu_name)
            ref = f"{comp.name}.{param}"
            if var is None:
                raise SnapshotError(f"{name}: {ref} is not a variable of {comp.fmu}")
            tunable = var.causality == "parameter" and var.variability == "tunable"
            free_input = var.causality == "input" and (comp.name, fmu_name) not in driven
            if not (tunable or free_input):
                what = f"a {var.variability} {var.causality}" + (
                    " driven by a connection" if var.causality == "input" else ""
                )
                now = repr(given[param]) if param in given else "its start value"
                was = repr(before[param]) if param in before else "its start value"
                raise SnapshotError(
                    f"{name}: {ref} = {now} (the snapshot's: {was}) cannot change: it is {what}; {_ALLOWED}"
                )
            value = given[param] if param in given else typed_start(var.start, var.type)
            changes.setdefault(comp.name, {})[fmu_name] = value
    return changes


def _same(a: Any, b: Any) -> bool:
    """Equal values, an int and the same float included, as the system description reads them."""
    return (a == b and type(a) is type(b)) or (
        isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool) and a == b
    )
