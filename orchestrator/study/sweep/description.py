"""The sweep description (TOML) and its complete check.

A sweep names a base scenario and what varies::

    base = "default"                       # shipped scenario name, .toml (relative to this file) or .ssp
    set = { "experiment.stop" = 10.0 }     # fixed changes of the base (optional)
    metrics = ["q1_err_max_30_40", "AC_all"]   # optional: the metrics kept (default: all)
    windows = [[30, 40]]                   # optional: error windows [s] (default: the last 10 s)
    keep_results = false                   # write every run's full results under runs/
    recycle_after = 250                    # samples instantiating FMUs per worker before it restarts
    from_snapshot = "A/snapshot-t20.snapshot"   # optional: every sample goes on from this snapshot

    [grid]                                 # full factorial over the axes, in the order written
    "controller.Lambda1" = [5, 10, 20]
    Lambda = { set = ["controller.Lambda1", "controller.Lambda2"], values = [5, 10] }   # linked: one value
    Gamma_scale = { scale = ["controller.Gamma1", "controller.Gamma2"], values = [0.5, 2] }  # x nominal

    [random]                               # the same draws for every grid point
    seed = 1
    samples = 200
    latin_hypercube = false
    [random.parameters]
    "plant.m2" = { relative = 0.2 }                         # uniform on nominal * [0.8, 1.2]
    "plant.K1" = { relative = 0.1, distribution = "normal" }  # normal, std = 0.1 * nominal
    "plant.m1" = { distribution = "uniform", low = 1.0, high = 1.4 }
    "plant.I1" = { distribution = "normal", mean = 0.009, std = 0.001 }
    "plant.R1" = { distribution = "lognormal", mu = -3.2, sigma = 0.1 }   # of ln(value)

Every problem is collected and reported at once, one line each (:class:`SweepDescriptionError`);
parameter names, causality and types are checked against the FMUs' model descriptions.

A sweep ``from_snapshot`` (a file of ``softarm run --snapshot-at``, relative to the description) steps
each sample from the snapshot's time only: its base must be the snapshot's system, and it may vary only
what FMI lets a run change after initialisation (tunable parameters, inputs that no connection drives,
such as a held reference or external torque, and ``experiment.stop``); its metrics are computed on
the whole table, whose rows before the snapshot's time come from the snapshot
(:mod:`orchestrator.snapshot`).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...errors import OrchestratorError, did_you_mean
from ...system import Value

__all__ = [
    "DISTRIBUTIONS",
    "Distribution",
    "SweepDescriptionError",
    "SweepSpec",
    "load_sweep",
    "study_names",
]

STUDY_DIR = Path(__file__).resolve().parent / "studies"
DISTRIBUTIONS = ("uniform", "normal", "lognormal")
_TOP_KEYS = {
    "base",
    "set",
    "grid",
    "random",
    "metrics",
    "windows",
    "keep_results",
    "recycle_after",
    "from_snapshot",
}
_RANDOM_KEYS = {"seed", "samples", "latin_hypercube", "parameters"}
_DIST_KEYS = {
    "uniform": {"low", "high"},
    "normal": {"mean", "std"},
    "lognormal": {"mu", "sigma"},
}
_EXPERIMENT_REAL = ("start", "stop", "step")
DEFAULT_RECYCLE_AFTER = 250
#: most samples in one sweep (a row per sample is held in memory, and the samples are drawn up front)
MAX_SAMPLES = 1_000_000


class SweepDescriptionError(OrchestratorError, ValueError):
    """A sweep description has problems; ``problems`` lists them, one line each."""

    def __init__(self, source: str, problems: Sequence[str]) -> None:
        self.problems = tuple(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problem(s), nothing was run:\n{lines}")


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn.

    Attributes
    ----------
    kind
        ``"uniform"`` (``a`` = low, ``b`` = high), ``"normal"`` (``a`` = mean, ``b`` = std) or
        ``"lognormal"`` (``a`` = mu, ``b`` = sigma of ln(value)).
    a, b
        The two numbers of the distribution, in the parameter's unit (lognormal: of its logarithm).
    """

    kind: str
    a: float
    b: float


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep description.

    Attributes
    ----------
    source
        The file (or shipped name) it came from.
    raw
        The description as read (TOML dict), kept in metadata.json.
    base
        The base scenario as given (name, or absolute .toml / .ssp path).
    fixed
        ``name -> value`` changes applied to every sample.
    grid
        Axis name -> values, in the order written.
    links
        Linked axes: axis name -> (``"set"`` or ``"scale"``, the parameters it sets or scales).
    draws
        Random parameter name -> distribution, in the order written.
    seed, samples, latin_hypercube
        Random draws (``samples`` = 1 and no draws when there is no ``[random]`` table).
    metrics
        The metric columns kept.
    windows
        Error windows [s].
    keep_results
        Write each run's full results under ``runs/``.
    recycle_after
        Samples that instantiated FMUs a worker process runs before it is restarted (bounds its memory;
        a worker keeps its FMU instances between samples, so normally only its first sample does).
    nominal
        Nominal value of every varied parameter (scenario value, else the FMU's start value).
    snapshot
        The snapshot file every sample goes on from (None: from the start).
    held
        The names in ``set`` and the varied ones that are inputs no connection drives (a sweep from a
        snapshot sets them once the snapshot's state is restored).
    """

    source: str
    raw: dict[str, Any]
    base: str
    fixed: dict[str, Value]
    grid: dict[str, tuple[Value, ...]]
    links: dict[str, tuple[str, tuple[str, ...]]]
    draws: dict[str, Distribution]
    seed: int | None
    samples: int
    latin_hypercube: bool
    metrics: tuple[str, ...]
    windows: tuple[tuple[float, float], ...]
    keep_results: bool
    recycle_after: int
    nominal: dict[str, Value] = field(default_factory=dict)
    snapshot: Path | None = None
    held: tuple[str, ...] = ()

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every varied parameter: grid axes, then random draws."""
        return (*self.grid, *self.draws)

    @property
    def size(self) -> int:
        """Number of samples: grid points times draws."""
        n = self.samples
        for values in self.grid.values():
            n *= len(values)
        return n

    def expand(self, values: Mapping[str, Value]) -> dict[str, Value]:
        """The parameter values of a sample: linked axes set or scale (nominal x value) their parameters."""
        out: dict[str, Value] = {}
        for name, value in values.items():
            mode, names = self.links.get(name, ("", (name,)))
            for p in names:
                out[p] = float(self.nominal[p]) * float(value) if mode == "scale" else value  # type: ignore[arg-type]
        return out

    def digest(self) -> str:
        """sha256 of the description as read: a journal belongs to exactly this description."""
        text = json.dumps(self.raw, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def study_names() -> tuple[str, ...]:
    """The sweeps shipped with softarm (``softarm sweep NAME``)."""
    return tuple(sorted(p.stem for p in STUDY_DIR.glob("*.toml")))


def resolve_sweep_path(spec: str | Path) -> Path:
    """The TOML file of a shipped study name or a path."""
    name = str(spec)
    if name in study_names():
        return STUDY_DIR / f"{name}.toml"
    path = Path(name)
    if not path.is_file():
        raise SweepDescriptionError(
            name,
            [f"no sweep {name!r}: give one of {', '.join(study_names())} or an existing .toml file"],
        )
    return path


def load_sweep(spec: str | Path, fmu_dir: Path, native: bool = False) -> tuple[SweepSpec, Any]:
    """Read and check a sweep description completely; return it with its base system.

    Parameters
    ----------
    spec
        A shipped study name or a sweep ``.toml`` file.
    fmu_dir
        Folder substituted for ``{fmus}`` in the base scenario.
    native
        The base runs softarm's native FMUs (:func:`..native.use_native`), its snapshot too.

    Returns
    -------
    (SweepSpec, orchestrator.system.System)
        The description and the base system with the fixed changes applied.

    Raises
    ------
    SweepDescriptionError
        Every problem found, one line each.
    """
    path = resolve_sweep_path(spec)
    source = str(spec)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepDescriptionError(source, [f"cannot be read: {exc}"]) from exc
    except tomllib.TOMLDecodeError as exc:
        raise SweepDescriptionError(source, [f"invalid TOML: {exc}"]) from exc
    return check_sweep(raw, source, path.resolve().parent, fmu_dir, native)


def check_sweep(
    raw: Mapping[str, Any], source: str, base_dir: Path, fmu_dir: Path, native: bool = False
) -> tuple[SweepSpec, Any]:
    """Check a sweep description given as a dict (see :func:`load_sweep`)."""
    problems: list[str] = []
    for key in raw:
        if key not in _TOP_KEYS:
            problems.append(f"unknown key {key!r}{did_you_mean(key, _TOP_KEYS)}")

    system, base = _base(raw, base_dir, fmu_dir, problems)
    if native and system is not None:
        from ..native import use_native

        system = use_native(system)
    snapshot = _snapshot_path(raw, base_dir, problems)
    params = _parameter_table(system, snapshot is not None) if system is not None else None

    fixed: dict[str, Value] = {}
    for name, value in _mapping(raw, "set", problems).items():
        if _check_name(name, params, problems, "set"):
            checked = _typed(value, params, name, f"set.{name}", problems)
            if checked is not None:
                fixed[name] = checked

    grid: dict[str, tuple[Value, ...]] = {}
    links: dict[str, tuple[str, tuple[str, ...]]] = {}
    for name, values in _mapping(raw, "grid", problems).items():
        key = f"grid.{name}"
        if isinstance(values, Mapping):  # a linked axis: one value for several parameters, or a scale
            linked = _linked_axis(name, values, params, problems)
            if linked is None:
                continue
            links[name], values, check_as = linked, values.get("values"), linked[1][0]
        else:
            if not _check_name(name, params, problems, "grid"):
                continue
            check_as = name
        if not isinstance(values, list):
            problems.append(f"{key}: must be a list of values, got {type(values).__name__}")
            continue
        if not values:
            problems.append(f"{key}: empty axis (give at least one value)")
            continue
        if name in links and links[name][0] == "scale":
            typed = [_scale_factor(v, f"{key}.values[{i}]", problems) for i, v in enumerate(values)]
        else:
            typed = [_typed(v, params, check_as, f"{key}[{i}]", problems) for i, v in enumerate(values)]
        if all(v is not None for v in typed):
            if len(set(map(repr, typed))) != len(typed):
                problems.append(f"{key}: a value is listed twice")
            grid[name] = tuple(typed)  # type: ignore[arg-type]

    draws, seed, samples, lhs = _random(raw, params, problems)
    varied = [p for axis in grid for p in (links[axis][1] if axis in links else (axis,))]
    for name in sorted({p for p in varied if varied.count(p) > 1}):
        problems.append(f"{name}: set by two grid axes (choose one)")
    for name in set(varied) & set(draws):
        problems.append(f"{name}: both a grid axis and a random draw (choose one)")
    for name in set(fixed) & (set(varied) | set(draws)):
        problems.append(f"{name}: in 'set' and varied as well (choose one)")
    if not grid and not draws and not problems:
        problems.append("nothing varies: give a [grid] axis or [random.parameters]")
    size = (samples if isinstance(samples, int) else 1) * math.prod(len(v) for v in grid.values())
    if size > MAX_SAMPLES:  # refused before any sample is drawn: each one is a row held in memory
        problems.append(
            f"{size} samples: a sweep has at most {MAX_SAMPLES} (its rows are held in memory); "
            "split it into several sweeps or give fewer grid values or random samples"
        )

    windows = _windows(raw, system, fixed, problems)
    from ..metrics import metric_names

    known = metric_names(windows)
    metrics = raw.get("metrics", list(known))
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        problems.append(f"metrics: must be a list of metric names, got {metrics!r}")
        metrics = list(known)
    for m in metrics:
        if m not in known:
            problems.append(f"metrics: unknown metric {m!r}{did_you_mean(m, known)}")
    keep = raw.get("keep_results", False)
    if not isinstance(keep, bool):
        problems.append(f"keep_results: must be true or false, got {keep!r}")
    recycle = raw.get("recycle_after", DEFAULT_RECYCLE_AFTER)
    if isinstance(recycle, bool) or not isinstance(recycle, int) or recycle < 1:
        problems.append(f"recycle_after: must be an integer >= 1, got {recycle!r}")

    nominal: dict[str, Value] = {}
    if params is not None:
        for name in draws:
            nominal[name] = _nominal(name, params, fixed)
            dist = draws[name]
            if dist.kind == "relative":
                nom = nominal[name]
                if not isinstance(nom, int | float) or isinstance(nom, bool) or nom == 0 or nom is None:
                    problems.append(
                        f"random.parameters.{name}: a relative spread needs a non-zero nominal value, "
                        f"the base has {nom!r}"
                    )
        for name in varied:
            nominal[name] = _nominal(name, params, fixed)
        for axis, (mode, names) in links.items():
            for name in names:
                nom = nominal.get(name)
                if mode == "scale" and (not isinstance(nom, int | float) or isinstance(nom, bool)):
                    problems.append(f"grid.{axis}: {name} has no numeric nominal value to scale ({nom!r})")
    held: tuple[str, ...] = ()
    if snapshot is not None and system is not None and not problems:
        held = _check_snapshot(snapshot, system, fixed, (*varied, *draws), problems)
    if problems:
        raise SweepDescriptionError(source, problems)
    draws = {name: _absolute(d, nominal[name]) for name, d in draws.items()}
    spec = SweepSpec(
        source=source,
        raw=dict(raw),
        base=base,
        fixed=fixed,
        grid=grid,
        links=links,
        draws=draws,
        seed=seed,
        samples=samples,
        latin_hypercube=lhs,
        metrics=tuple(metrics),
        windows=windows,
        keep_results=keep,
        recycle_after=recycle,
        nominal=nominal,
        snapshot=snapshot,
        held=held,
    )
    from .task import apply_values

    return spec, apply_values(system, {k: v for k, v in fixed.items() if k not in held})


# ------------------------------------------------------------------------------------- pieces
def _base(raw: Mapping[str, Any], base_dir: Path, fmu_dir: Path, problems: list[str]) -> tuple[Any, str]:
    from ..runs import load_scenario, missing_fmus, scenario_names

    base = raw.get("base")
    if base is None:
        problems.append("base: missing (a shipped scenario name, a .toml or an .ssp file)")
        return None, ""
    if not isinstance(base, str):
        problems.append(f"base: must be a scenario name or path string, got {base!r}")
        return None, ""
    if base not in scenario_names() and not Path(base).is_absolute():
        candidate = base_dir / base
        base = str(candidate) if candidate.exists() else base
    try:
        system, _ = load_scenario(base, fmu_dir)
    except OrchestratorError as exc:
        problems.append(f"base: {exc}")
        return None, base
    missing = missing_fmus(system)
    if missing:
        problems.append(f"base: FMU(s) missing: {', '.join(map(str, missing))} (run `softarm build`)")
        return None, base
    return system, base


def _snapshot_path(raw: Mapping[str, Any], base_dir: Path, problems: list[str]) -> Path | None:
    """``from_snapshot``, relative to the description's folder; None without one."""
    given = raw.get("from_snapshot")
    if given is None:
        return None
    if not isinstance(given, str):
        problems.append(f"from_snapshot: must be a file name, got {given!r}")
        return None
    path = (base_dir / given).resolve()
    if not path.is_file():
        problems.append(f"from_snapshot: {path} is not a file")
        return None
    return path


def _check_snapshot(
    path: Path, system: Any, fixed: Mapping[str, Value], varied: Sequence[str], problems: list[str]
) -> tuple[str, ...]:
    """Check that the base (with ``set``) goes on from the snapshot and that every varied name may change
    after initialisation; the names in ``set`` and ``varied`` that are held inputs."""
    from ...snapshot import SnapshotError, check_snapshot, held_inputs, read_snapshot, why_not_changeable
    from .task import apply_values

    try:
        snapshot = read_snapshot(path)
        rest, _ = held_inputs(system, fixed)
        check_snapshot(snapshot, apply_values(system, rest))
        names = (*fixed, *varied)
        held = tuple(n for n in names if n not in held_inputs(system, {n: 0.0})[0])
    except SnapshotError as exc:
        problems.append(f"from_snapshot: {exc}")
        return ()
    for name in dict.fromkeys(varied):
        why = why_not_changeable(system, name)
        if why is not None:
            problems.append(f"{name}: cannot vary in a sweep from a snapshot: {why}")
    return held


def _parameter_table(system: Any, held_inputs: bool = False) -> dict[str, tuple[str, Value | None]]:
    """``instance.contract_name -> (type, start)`` of every parameter of every FMU, plus experiment;
    ``held_inputs``: the inputs no connection drives too (a sweep from a snapshot sets them)."""
    from ...interface import fmu_interface, typed_start

    table: dict[str, tuple[str, Value | None]] = {f"experiment.{k}": ("Real", None) for k in _EXPERIMENT_REAL}
    driven = {(c.target, c.target_var) for c in system.connections}
    for comp in system.components:
        if comp.fmu is None:
            continue
        back = {fmu_name: contract for contract, fmu_name in comp.rename.items()}
        for v in fmu_interface(comp.fmu).variables.values():
            held = v.causality == "input" and (comp.name, back.get(v.name, v.name)) not in driven
            if v.causality != "parameter" and not (held_inputs and held):
                continue
            table[f"{comp.name}.{back.get(v.name, v.name)}"] = (v.type, typed_start(v.start, v.type))
        for pname, value in comp.parameters.items():
            key = f"{comp.name}.{pname}"
            if key in table:
                table[key] = (table[key][0], value)
    exp = system.experiment
    for k in _EXPERIMENT_REAL:
        table[f"experiment.{k}"] = ("Real", float(getattr(exp, k)))
    return table


def _check_name(name: str, params: Mapping[str, Any] | None, problems: list[str], section: str) -> bool:
    inst, dot, var = name.partition(".")
    if not dot or not inst or not var:
        problems.append(f"{section}.{name}: must be 'instance.parameter' or 'experiment.KEY'")
        return False
    if params is None:
        return False  # the base failed: names cannot be checked (already reported)
    if name not in params:
        problems.append(f"{section}.{name}: unknown parameter{did_you_mean(name, params)}")
        return False
    return True


def _typed(
    value: Any, params: Mapping[str, tuple[str, Any]] | None, name: str, key: str, problems: list[str]
) -> Value | None:
    vtype = params[name][0] if params is not None else "Real"
    ok = {
        "Real": isinstance(value, int | float) and not isinstance(value, bool),
        "Integer": isinstance(value, int) and not isinstance(value, bool),
        "Boolean": isinstance(value, bool),
        "String": isinstance(value, str),
        "Enumeration": isinstance(value, int) and not isinstance(value, bool),
    }.get(vtype, False)
    if not ok:
        problems.append(f"{key}: {name} is a {vtype} parameter, got {value!r} ({type(value).__name__})")
        return None
    if vtype == "Real":
        if not math.isfinite(value):
            problems.append(f"{key}: must be finite, got {value!r}")
            return None
        return float(value)
    return value


def _mapping(raw: Mapping[str, Any], key: str, problems: list[str]) -> Mapping[str, Any]:
    value = raw.get(key, {})
    if not isinstance(value, Mapping):
        problems.append(f"{key}: must be a table, got {type(value).__name__}")
        return {}
    return value


def _random(
    raw: Mapping[str, Any], params: Mapping[str, tuple[str, Any]] | None, problems: list[str]
) -> tuple[dict[str, Distribution], int | None, int, bool]:
    table = _mapping(raw, "random", problems)
    if not table:
        return {}, None, 1, False
    for key in table:
        if key not in _RANDOM_KEYS:
            problems.append(f"random: unknown key {key!r}{did_you_mean(key, _RANDOM_KEYS)}")
    seed = table.get("seed")
    if seed is None:
        problems.append("random.seed: missing (random draws need a seed, an integer >= 0)")
    elif isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        problems.append(f"random.seed: must be an integer >= 0, got {seed!r}")
        seed = None
    samples = table.get("samples")
    if samples is None:
        problems.append("random.samples: missing (the number of draws, an integer >= 1)")
        samples = 1
    elif isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        problems.append(f"random.samples: must be an integer >= 1, got {samples!r}")
        samples = 1
    lhs = table.get("latin_hypercube", False)
    if not isinstance(lhs, bool):
        problems.append(f"random.latin_hypercube: must be true or false, got {lhs!r}")
        lhs = False
    draws: dict[str, Distribution] = {}
    entries = _mapping(table, "parameters", problems)
    if not entries:
        problems.append("random.parameters: missing or empty (give at least one parameter to draw)")
    for name, entry in entries.items():
        key = f"random.parameters.{name}"
        if not _check_name(name, params, problems, "random.parameters"):
            continue
        if params is not None and params[name][0] != "Real":
            problems.append(f"{key}: only Real parameters can be drawn, {name} is {params[name][0]}")
            continue
        dist = _distribution(entry, key, problems)
        if dist is not None:
            draws[name] = dist
    return draws, seed, samples, lhs


def _distribution(entry: Any, key: str, problems: list[str]) -> Distribution | None:
    if not isinstance(entry, Mapping):
        problems.append(f"{key}: must be a table such as {{ relative = 0.2 }}, got {entry!r}")
        return None
    kind = entry.get("distribution", "uniform")
    if kind not in DISTRIBUTIONS:
        problems.append(f"{key}.distribution: must be one of {', '.join(DISTRIBUTIONS)}, got {kind!r}")
        return None
    numbers: dict[str, float] = {}
    for k, v in entry.items():
        if k == "distribution":
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            problems.append(f"{key}.{k}: must be a finite number, got {v!r}")
            return None
        numbers[k] = float(v)
    if "relative" in numbers:
        extra = set(numbers) - {"relative"}
        if extra:
            problems.append(f"{key}: 'relative' cannot be combined with {', '.join(sorted(extra))}")
            return None
        if kind == "lognormal":
            problems.append(f"{key}: a relative spread is uniform or normal, not lognormal")
            return None
        if numbers["relative"] <= 0:
            problems.append(f"{key}.relative: the spread must be > 0, got {numbers['relative']:g}")
            return None
        if kind == "uniform" and numbers["relative"] >= 1:
            problems.append(
                f"{key}.relative: a uniform relative spread must be < 1, got {numbers['relative']:g}"
            )
            return None
        return Distribution("relative", 0.0 if kind == "uniform" else 1.0, numbers["relative"])
    need = _DIST_KEYS[kind]
    unknown = set(numbers) - need
    missing = need - set(numbers)
    if unknown or missing:
        problems.append(
            f"{key}: a {kind} draw needs {' and '.join(sorted(need))} (or relative)"
            + (f"; unknown {', '.join(sorted(unknown))}" if unknown else "")
        )
        return None
    if kind == "uniform" and not numbers["low"] < numbers["high"]:
        problems.append(f"{key}: low must be < high, got {numbers['low']:g} and {numbers['high']:g}")
        return None
    spread = {"normal": "std", "lognormal": "sigma"}.get(kind)
    if spread is not None and numbers[spread] <= 0:
        problems.append(f"{key}.{spread}: the spread must be > 0, got {numbers[spread]:g}")
        return None
    a, b = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mu", "sigma")}[kind]
    return Distribution(kind, numbers[a], numbers[b])


def _linked_axis(
    name: str, table: Mapping[str, Any], params: Mapping[str, Any] | None, problems: list[str]
) -> tuple[str, tuple[str, ...]] | None:
    key = f"grid.{name}"
    modes = [m for m in ("set", "scale") if m in table]
    unknown = set(table) - {"set", "scale", "values"}
    if unknown:
        problems.append(
            f"{key}: unknown key(s) {', '.join(sorted(unknown))} (a linked axis has set or scale, and values)"
        )
        return None
    if len(modes) != 1:
        problems.append(f"{key}: a linked axis needs exactly one of set = [...] or scale = [...], and values")
        return None
    names = table[modes[0]]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        problems.append(f"{key}.{modes[0]}: must be a non-empty list of parameter names, got {names!r}")
        return None
    if "values" not in table:
        problems.append(f"{key}.values: missing (the values of the axis)")
        return None
    if not all([_check_name(n, params, problems, key) for n in names]):
        return None
    if modes[0] == "scale":
        bad = [n for n in names if params[n][0] != "Real"]  # type: ignore[index]
        if bad:
            problems.append(f"{key}.scale: only Real parameters can be scaled, not {', '.join(bad)}")
            return None
    else:
        types = {params[n][0] for n in names}  # type: ignore[index]
        if len(types) > 1:
            problems.append(f"{key}.set: the parameters have different types ({', '.join(sorted(types))})")
            return None
    return modes[0], tuple(names)


def _scale_factor(value: Any, key: str, problems: list[str]) -> float | None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        problems.append(f"{key}: a scale factor must be a finite number > 0, got {value!r}")
        return None
    return float(value)


def _absolute(dist: Distribution, nominal: Value) -> Distribution:
    """A relative spread as an absolute distribution around the nominal value."""
    if dist.kind != "relative":
        return dist
    nom = float(nominal)  # type: ignore[arg-type]
    if dist.a == 0.0:  # uniform
        lo, hi = sorted((nom * (1.0 - dist.b), nom * (1.0 + dist.b)))
        return Distribution("uniform", lo, hi)
    return Distribution("normal", nom, abs(nom) * dist.b)


def _nominal(name: str, params: Mapping[str, tuple[str, Any]], fixed: Mapping[str, Value]) -> Value:
    return fixed[name] if name in fixed else params[name][1]


def _windows(
    raw: Mapping[str, Any], system: Any, fixed: Mapping[str, Value], problems: list[str]
) -> tuple[tuple[float, float], ...]:
    from ..metrics import default_windows

    start = float(fixed.get("experiment.start", system.experiment.start if system else 0.0))
    stop = float(fixed.get("experiment.stop", system.experiment.stop if system else 1.0))
    value = raw.get("windows")
    if value is None:
        return default_windows(start, stop)
    out: list[tuple[float, float]] = []
    if not isinstance(value, list) or not value:
        problems.append(f"windows: must be a non-empty list of [a, b] pairs [s], got {value!r}")
        return default_windows(start, stop)
    for i, w in enumerate(value):
        if (
            not isinstance(w, list)
            or len(w) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in w)
        ):
            problems.append(f"windows[{i}]: must be [a, b] in seconds, got {w!r}")
            continue
        a, b = float(w[0]), float(w[1])
        if not start <= a < b <= stop:
            problems.append(
                f"windows[{i}]: need {start:g} <= a < b <= {stop:g} (the experiment), got [{a:g}, {b:g}]"
            )
            continue
        out.append((a, b))
    return tuple(out) or default_windows(start, stop)
