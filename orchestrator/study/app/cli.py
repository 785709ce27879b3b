"""The ``softarm`` command: build the FMUs, run scenarios, check FMUs, verify and plot results."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, TextIO

from ...errors import OrchestratorError  # numpy-free: a fast --help
from ..errors import AcceptanceError

if TYPE_CHECKING:
    from ...runner import RunOutcome, StudyOutcome

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: the status of a command whose reader closed its output early, as a program that SIGPIPE ended (128 + 13)
EXIT_BROKEN_PIPE = 141


def os_error_text(exc: OSError) -> str:
    """An OSError as a sentence naming the path: ``results: Permission denied``, not ``[Errno 13] ...``."""
    if exc.filename is None:
        return exc.strerror or str(exc)
    paths = f"{exc.filename} -> {exc.filename2}" if exc.filename2 is not None else str(exc.filename)
    return f"{paths}: {exc.strerror or exc}"


def _stdout_closed() -> bool:
    """Whether standard output is a pipe whose reader is gone (poll says POLLERR); if so it is pointed at
    /dev/null, so that the interpreter's last flush at exit has nowhere to fail."""
    import select

    try:
        fd = sys.stdout.fileno()
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        gone = any(events & select.POLLERR for _, events in poll.poll(0))
    except (OSError, ValueError, AttributeError):  # no file descriptor (a test's capture), no poll
        return False
    if not gone:
        return False
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return True


#: the commands after which the program (:func:`program`) ends without the interpreter's teardown: a
#: sweep's process has loaded Dask, pandas and pyarrow, whose teardown (every module freed) takes
#: about 0.1 s once everything of the sweep is written, closed and reported
_NO_TEARDOWN = ("sweep",)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``softarm`` command with the arguments ``argv`` (default: the program's); returns the exit
    status."""
    return _command(argv)[1]


def program() -> NoReturn:
    """The ``softarm`` program (its console script, ``python -m softarm``): :func:`main`, then the exit;
    after a command of :data:`_NO_TEARDOWN`, with the output flushed and without the interpreter's
    teardown (as a run's child process ends)."""
    command, status = _command(None)
    if command in _NO_TEARDOWN:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError, AttributeError):  # closed, or none
                stream.flush()
        os._exit(status)
    raise SystemExit(status)


def _command(argv: Sequence[str] | None) -> tuple[str | None, int]:
    """The command that ran (None: none) and its exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return None, EXIT_USAGE
    return args.command, _handled(args)


def _handled(args: argparse.Namespace) -> int:
    """Run the command of ``args``; its exit status, errors reported on one line each."""
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(_one_line_warnings(args.command))
            _ssp_folder(args, stack)
            return args.handler(args)
    except (OrchestratorError, AcceptanceError) as exc:
        # one line per problem (a preflight or form check lists every problem it found)
        for line in getattr(exc, "problems", None) or (str(exc),):
            print(f"softarm {args.command}: {line}", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError as exc:
        if exc.filename is None and _stdout_closed():  # `softarm params | head`: the reader has enough
            return EXIT_BROKEN_PIPE
        print(f"softarm {args.command}: {os_error_text(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a path that cannot be read or written: the message names it
        print(f"softarm {args.command}: {os_error_text(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"softarm {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print(
            f"softarm {args.command}: out of memory (the run's rows are limited to "
            "softarm.orchestrator.master.MAX_ROW_BYTES; less memory was available)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    except Exception as exc:  # a defect of softarm: one line, the traceback only on request
        if os.environ.get("SOFTARM_TRACEBACK"):
            raise
        text = " ".join(str(exc).split())
        print(
            f"softarm {args.command}: internal error ({type(exc).__name__}: {text}); "
            "SOFTARM_TRACEBACK=1 shows where",
            file=sys.stderr,
        )
        return EXIT_FAILED


@contextlib.contextmanager
def _one_line_warnings(command: str) -> Iterator[None]:
    """Print softarm's own warnings (an SSP that breaks the schema) as one line each, once."""
    shown: set[str] = set()
    with warnings.catch_warnings():
        default = warnings.showwarning

        def show(
            message: Warning | str,
            category: type[Warning],
            filename: str,
            lineno: int,
            file: TextIO | None = None,
            line: str | None = None,
        ) -> None:
            from ...ssp import SSPSchemaWarning

            if not issubclass(category, SSPSchemaWarning):
                default(message, category, filename, lineno, file, line)
            elif str(message) not in shown:
                shown.add(str(message))
                print(f"softarm {command}: warning: {message}", file=sys.stderr)

        warnings.showwarning = show
        yield


def _ssp_folder(args: argparse.Namespace, stack: contextlib.ExitStack) -> None:
    """Where an SSP scenario's FMUs are unpacked: ``--ssp-extract-dir`` (kept), else a temporary
    folder removed when the command ends, whatever the outcome."""
    if not str(getattr(args, "scenario", None) or "").endswith(".ssp"):
        return
    kept = getattr(args, "ssp_extract_dir", None)
    if kept is not None:
        args.ssp_folder = Path(os.path.abspath(kept))
    else:
        args.ssp_folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="softarm_ssp_")))


def _platform_names() -> list[str]:
    from ....fmus.platforms import PLATFORMS

    return [p.name for p in PLATFORMS]


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose message for a misspelt command or choice suggests the closest ones."""

    def error(self, message: str) -> NoReturn:
        from ...errors import did_you_mean

        found = re.search(r"invalid choice: '(?P<given>[^']*)' \(choose from (?P<choices>.*)\)", message)
        if found is not None:
            choices = [c.strip().strip("'\"") for c in found["choices"].split(",")]
            hint = did_you_mean(found["given"], choices)
            if hint:
                message = f"{message[: found.start()]}invalid choice: '{found['given']}'{hint}"
        super().error(message)


def _parser() -> argparse.ArgumentParser:
    from ..runs import scenario_names

    parser = _Parser(
        prog="softarm",
        description="FMI co-simulation of a soft robot arm: adaptive position and kernel-based "
        "stiffness control.",
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the package version and the build identity (GUID, code bundle) of the built FMUs",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("build", help="build SoftArmPlant.fmu, SoftArmController.fmu and TorquePulse.fmu")
    p.add_argument("--out", type=Path, default=None, help="destination folder (default: fmus/)")
    p.add_argument(
        "--native",
        action="store_true",
        help="build SoftArmPlantNative.fmu, SoftArmControllerNative.fmu and TorquePulseNative.fmu: the same "
        "models in C, no Python (needs a C compiler), with a binary for linux64, win64 and aarch64-linux "
        "(each platform whose compiler is missing is skipped) and their C sources",
    )
    p.add_argument(
        "--platform",
        action="append",
        choices=_platform_names(),
        default=None,
        metavar="PLATFORM",
        help=f"with --native: build for this platform only ({', '.join(_platform_names())}; repeatable; "
        "default: all)",
    )
    p.set_defaults(handler=_build)

    p = sub.add_parser("run", help="run a scenario and write results, exchange table, metadata and figures")
    p.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help=f"shipped scenario ({', '.join(scenario_names())}; default: default), "
        "a .toml system description or an .ssp archive",
    )
    p.add_argument(
        "--plant", type=Path, help="use this FMU as the plant (same contract, or renamed in the scenario)"
    )
    p.add_argument("--controller", type=Path, help="use this FMU as the controller")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="INSTANCE.PARAM=VALUE",
        help="override a parameter (or experiment.KEY=VALUE); repeatable",
    )
    p.add_argument("--out", type=Path, default=Path("results"), help="result folder (default: results/)")
    p.add_argument(
        "--no-companion",
        action="store_true",
        help="skip the reference run (default: run B with constant stiffness, for AC7 and the decoupling "
        "figure; disturbance: the same run without the pulses)",
    )
    p.add_argument("--no-figures", action="store_true", help="write data only")
    p.add_argument(
        "--csv",
        action="store_true",
        help="also write results.csv and exchange.csv, the CSV text of results.npz and exchange.npz",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="runs (A, B) at the same time, each in its own process (default: one per usable core)",
    )
    p.add_argument(
        "--discard-previous",
        action="store_true",
        help="if this run does not finish, remove the previous results in --out too (default: keep them)",
    )
    p.add_argument(
        "--native",
        action="store_true",
        help="use the native FMUs (the same models in C, no Python; built first when needed)",
    )
    p.add_argument(
        "--snapshot-at",
        dest="snapshot_at",
        action="append",
        default=[],
        metavar="T[,T...]",
        help="write a snapshot of every run at these communication points [s] into its folder "
        "(snapshot-t<T>.snapshot: every FMU's state and the master's); repeatable",
    )
    p.add_argument(
        "--from-snapshot",
        dest="from_snapshot",
        type=Path,
        default=None,
        metavar="FILE",
        help="go on from this snapshot (one run, no companion): it steps from the snapshot's time on, and "
        "its table (the rows before that time taken from the snapshot) is the uninterrupted run's; "
        "--set may change only tunable parameters, unconnected inputs and experiment.stop; SCENARIO "
        "(or --native) names the FMUs to use, default: the snapshot's",
    )
    p.add_argument(
        "--initial-fmu-state",
        dest="initial_states",
        action="append",
        default=[],
        metavar="INSTANCE=FILE",
        help="start INSTANCE from this serialized FMU state (put in after initialisation): a state file of "
        "fmusim's --final-fmu-state-file, or a snapshot's fmu-states/INSTANCE.fmustate; repeatable",
    )
    _ssp_options(p)
    p.set_defaults(handler=_run)

    p = sub.add_parser("verify", help="compute the acceptance checks AC1-AC10 of a result folder")
    p.add_argument("directory", type=Path, help="a result folder of `softarm run` (or exchange.csv files)")
    p.add_argument(
        "--strict",
        action="store_true",
        help="demand the paper's full set: a check that cannot apply to the run (N/A) counts as a failure",
    )
    p.set_defaults(handler=_verify)

    p = sub.add_parser("plot", help="redraw the figures of a result folder from its exchange table")
    p.add_argument("directory", type=Path, help="a result folder of `softarm run`")
    p.set_defaults(handler=_plot)

    p = sub.add_parser("check", help="check a candidate FMU against the softarm plant or controller contract")
    p.add_argument("fmu", type=Path, help="the FMU file to check")
    p.add_argument(
        "--role", choices=("plant", "controller"), required=True, help="the contract to check it against"
    )
    p.add_argument(
        "--rename",
        action="append",
        default=[],
        metavar="CONTRACT=FMU_NAME",
        help="the FMU's name for a contract variable; repeatable",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="read the renames from the role's entry in this scenario (.toml), as `softarm run` does",
    )
    p.set_defaults(handler=_check)

    p = sub.add_parser("qualify", help="test a component for a role in levels and write a report")
    p.add_argument("fmu", type=Path, nargs="?", default=None, help="the FMU (default: the scenario's)")
    p.add_argument(
        "--role", choices=("plant", "controller"), required=True, help="the role the component is tested for"
    )
    p.add_argument("--scenario", type=Path, default=None, help="renames and transformations from this .toml")
    p.add_argument(
        "--rename",
        action="append",
        default=[],
        metavar="CONTRACT=FMU_NAME",
        help="the FMU's name of a contract variable; repeatable",
    )
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="LEVEL,...",
        help="run only these levels: contract, fmi, reference, closed-loop, robustness",
    )
    p.add_argument("--skip", action="append", default=[], metavar="LEVEL,...", help="leave these levels out")
    p.add_argument(
        "--tolerance",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a tolerance (q_abs, S_rel, closed_q_abs, fmi_timeout, ...); repeatable",
    )
    p.add_argument("--report", type=Path, required=True, metavar="DIR", help="report folder")
    p.set_defaults(handler=_qualify)

    p = sub.add_parser(
        "cross-check",
        help="write the native FMUs as an FMI cross-check vendor folder (FMUs, reference results, inputs, "
        "FMPy's import on this machine)",
    )
    p.add_argument("out", type=Path, help="the folder to write (new or empty)")
    p.add_argument(
        "--fmus",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the native FMUs are (built there first when missing or stale; default: where "
        "`softarm build` puts them)",
    )
    p.add_argument(
        "--stop",
        type=float,
        default=None,
        help="length of the references' closed loop [s] (default and at most 2)",
    )
    p.set_defaults(handler=_cross_check)

    p = sub.add_parser(
        "linearize",
        help="the plant's A, B, C, D and the eigenvalues of A at an operating point, from the FMU's exact "
        "directional derivatives",
    )
    p.add_argument(
        "--state",
        nargs=4,
        type=float,
        metavar=("Q1", "Q2", "Q1DOT", "Q2DOT"),
        help="the state [rad, rad, rad/s, rad/s] (default: the FMU's initial posture, at rest)",
    )
    p.add_argument(
        "--pressures",
        nargs=4,
        type=float,
        metavar=("P1A", "P1B", "P2A", "P2B"),
        help="the muscle pressures [Pa] (default: the FMU's start values, which hold the initial posture)",
    )
    p.add_argument(
        "--tau-ext", nargs=2, type=float, metavar=("TAU1", "TAU2"), help="external torques [N.m] (default 0)"
    )
    p.add_argument(
        "--results",
        type=Path,
        metavar="DIR",
        help="a result folder of `softarm run`: the point is its run's plant state and pressures at --time",
    )
    p.add_argument("--time", type=float, metavar="T", help="with --results: the time of the run [s]")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PARAM=VALUE",
        help="a plant parameter (m2=1.0 or plant.m2=1.0; over the run's with --results); repeatable",
    )
    p.add_argument(
        "--fmu",
        type=Path,
        default=None,
        help="an FMI 2.0 FMU with Model Exchange and directional derivatives (default: the native plant "
        "SoftArmPlantNative.fmu, built first when needed)",
    )
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the result as JSON")
    p.set_defaults(handler=_linearize)

    p = sub.add_parser("env", help="print the environment a non-Python FMI host needs for these FMUs")
    p.set_defaults(handler=_env)

    p = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive with its FMUs")
    p.add_argument("scenario", help="shipped scenario name or .toml file")
    p.add_argument("out", type=Path, help="the .ssp file to write")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="INSTANCE.PARAM=VALUE",
        help="override a parameter (or experiment.KEY=VALUE) in the archive's system; repeatable",
    )
    p.add_argument(
        "--native",
        action="store_true",
        help="put the native FMUs in the archive (the same models in C, no Python; built first when needed)",
    )
    _ssp_options(p)
    p.set_defaults(handler=_export_ssp)

    p = sub.add_parser("sweep", help="run a parameter grid / Monte Carlo sweep of co-simulations on Dask")
    p.add_argument("description", help="shipped study (robustness, gains) or a sweep .toml file")
    p.add_argument("--out", type=Path, required=True, help="result folder")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler")
    p.add_argument("--workers", type=int, help="local cluster size (default: one worker process per core)")
    p.add_argument("--serial", action="store_true", help="run the samples one by one in this process")
    p.add_argument("--resume", action="store_true", help="run only the samples missing in --out")
    p.add_argument("--no-figures", action="store_true", help="write the table only")
    p.add_argument(
        "--native",
        action="store_true",
        help="use the native FMUs (the same models in C, no Python; built first when needed)",
    )
    p.set_defaults(handler=_sweep)

    p = sub.add_parser(
        "export-rows", help="write the result files and figures of an interrupted run from the rows it kept"
    )
    p.add_argument("directory", type=Path, help="the partial folder (DIR.partial-<time>) of the run")
    p.add_argument("--no-figures", action="store_true", help="write the tables only")
    p.add_argument("--csv", action="store_true", help="also write results.csv and exchange.csv")
    p.set_defaults(handler=_export_rows)

    p = sub.add_parser("clean", help="list (and with --yes remove) the partial and replaced folders of DIR")
    p.add_argument("directory", type=Path, help="the output folder (--out) of runs or sweeps")
    p.add_argument("--yes", action="store_true", help="remove them (default: only list them)")
    p.set_defaults(handler=_clean)

    p = sub.add_parser("scenarios", help="list the shipped scenarios with a one-line description each")
    p.set_defaults(handler=_scenarios)

    p = sub.add_parser(
        "params", help="list every parameter a --set may change: value, unit and range, from the FMUs"
    )
    p.add_argument(
        "scenario",
        nargs="?",
        default="default",
        help="shipped scenario or .toml system description (default: default)",
    )
    p.set_defaults(handler=_params)
    return parser


class _VersionAction(argparse.Action):
    """``--version``: computed when asked (it reads the built FMUs), then exits like argparse's own."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        print(version_text())
        parser.exit()


def version_text() -> str:
    """``softarm --version``: the package version, then one line per built FMU (or where they go)."""
    from ....fmus.build import default_fmu_dir
    from ...provenance import softarm_version
    from .api import fmu_builds

    lines = [f"softarm {softarm_version()}"]
    builds = fmu_builds()
    for role, found in builds.items():
        detail = found.get("error") or f"GUID {found['guid']}, code {found['bundle'] or 'not bundled'}"
        lines.append(f"  {role}: {found['path']} ({detail})")
    if not builds:
        lines.append(f"  no FMUs built yet in {default_fmu_dir()} (softarm build)")
    return "\n".join(lines)


def _ssp_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ssp-extract-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="SSP scenario: unpack its FMUs into DIR and keep them (metadata.json points there); "
        "default: a temporary folder removed when the run ends",
    )
    p.add_argument(
        "--ssp-allow-outside",
        action="store_true",
        help="SSP scenario: accept a component source outside the archive (absolute, or leading out "
        "with ..); refused by default",
    )


# --------------------------------------------------------------------------------- commands
def _build(args: argparse.Namespace) -> int:
    from ....fmus.build import BuildError
    from .api import build

    if args.platform is not None and not args.native:
        print(
            "softarm build: --platform needs --native (the pythonfmu FMUs are built for linux64)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    platforms = None if args.platform is None else tuple(args.platform)
    try:
        built = build(args.out, native=args.native, platforms=platforms)
    except BuildError as exc:  # e.g. no C compiler for --native: nothing was built
        print(f"softarm build: {exc}", file=sys.stderr)
        return EXIT_FAILED
    for fmu in built.values():
        print(f"built {fmu}")
    if args.native:  # and their FMI 3.0 versions beside them (SoftArmPlantNative3.fmu ...)
        for fmu in built.values():
            fmi3 = fmu.with_name(f"{fmu.stem}3{fmu.suffix}")
            if fmi3.is_file():
                print(f"built {fmi3}")
    return EXIT_OK


def _prepared_system(
    scenario: str | None,
    overrides: list[str],
    plant: Path | None = None,
    controller: Path | None = None,
    args: argparse.Namespace | None = None,
    memo: dict | None = None,
):
    """The checked system (:func:`orchestrator.study.preflight.prepare_system`): every check, nothing
    touched."""
    from ..preflight import prepare_system

    return prepare_system(
        scenario,
        overrides,
        plant,
        controller,
        ssp_dir=getattr(args, "ssp_folder", None),
        ssp_allow_outside=bool(getattr(args, "ssp_allow_outside", False)),
        report=lambda line: print(line, file=sys.stderr),
        memo=memo,
    )


def _run(args: argparse.Namespace) -> int:
    from .api import run_into_folder, snapshot_times

    outcome = run_into_folder(
        args.scenario,
        args.overrides,
        args.out,
        plant=args.plant,
        controller=args.controller,
        companion=not args.no_companion,
        jobs=args.jobs,
        draw=not args.no_figures,
        discard_previous=args.discard_previous,
        ssp_dir=getattr(args, "ssp_folder", None),
        ssp_allow_outside=args.ssp_allow_outside,
        native=args.native,
        snapshot_at=snapshot_times(",".join(args.snapshot_at)),
        from_snapshot=args.from_snapshot,
        initial_states=_pairs(args.initial_states, "--initial-fmu-state"),
        csv=args.csv,
    )
    return report_study(outcome)


def _pairs(items: Sequence[str], option: str) -> dict[str, Path]:
    """``INSTANCE=FILE`` options as a dict; ApiError for one without ``=``."""
    from .api import ApiError

    pairs = {}
    for item in items:
        name, eq, path = item.partition("=")
        if not eq or not name.strip() or not path.strip():
            raise ApiError(f"{option} {item!r}: give INSTANCE=FILE")
        pairs[name.strip()] = Path(path.strip())
    return pairs


def report_study(outcome: StudyOutcome, say: Callable[[str], None] | None = None) -> int:
    """What ``softarm run`` prints when its study has ended (on stderr, or ``say``); the exit status.

    0: every run finished and is in place; 1: a run failed; 130: stopped (a signal, a stop token).
    """
    from ...console import print_conversions, print_messages

    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    if outcome.folder is None:
        said = f"softarm run: stopped by {outcome.stopped_by} before the run started"
        say(f"{said}; {outcome.target} is untouched")
        return EXIT_INTERRUPTED
    for run in outcome.runs:
        report = run.report
        if report is None:
            say(f"  {run.label}: not run")
            continue
        if report.rows is not None:
            wall = report.stepping_wall_time_s
            copied = report.rows_from_snapshot
            rows = f"{report.rows} rows ({copied} from the snapshot)" if copied else f"{report.rows} rows"
            say(f"  {rows}, stepping {wall:.2f} s wall; wrote {', '.join(run.files)}")
        print_conversions(report.conversions)
        shown = set(report.error_log)
        print_messages([m for m in report.messages if m not in shown], outcome.folder / run.rel)
        if not report.ok:
            kind = "interrupted" if report.status == "interrupted" else "failed"
            say(f"softarm run: {run.label} {kind}: {report.error_text}")
            if report.rows:
                say(_kept_rows(run, outcome.folder / run.rel))
    if outcome.ok:
        _mention_leftovers(outcome.target, say)
        return EXIT_OK
    if outcome.error is not None:
        say(f"softarm run: {outcome.error}")
    say(f"  the partial results are in {outcome.folder} (not a complete run: verify and plot refuse it)")
    if outcome.previous == "removed":
        say(f"  the previous results in {outcome.target} were removed (--discard-previous)")
    elif outcome.previous == "untouched":
        say(f"  the previous results in {outcome.target} are untouched")
    _mention_leftovers(outcome.target, say)
    return EXIT_INTERRUPTED if outcome.status == "interrupted" else EXIT_FAILED


def _kept_rows(run: RunOutcome, folder: Path) -> str:
    """What became of an unfinished run's rows: the file that holds them all, or that none does."""
    from ...results import CSV_NAME, RECORDED_NAME, RESULTS_NAME

    report = run.report
    if report is None:  # not run: no rows (the caller asks only for a run that kept some)
        return f"  {run.label}: not run"
    span = f"t = {report.first_time:.9g} ... {report.last_time:.9g} s"
    if RECORDED_NAME in report.files:
        return (
            f"  the {report.rows} rows recorded, {span}, are kept in {folder / RECORDED_NAME}; "
            f"`softarm export-rows {folder}` writes its result files and figures"
        )
    for name in (RESULTS_NAME, CSV_NAME):
        if name in report.files:
            return f"  the {report.rows} rows recorded, {span}, are kept in {folder / name}"
    return f"  the {report.rows} rows recorded, {span}, were not written to disk (see the error above)"


def _mention_leftovers(out: Path, say: Callable[[str], None]) -> None:
    """Say how many partial and replaced folders ``out`` has when there are more than a few."""
    from ...outdir import LEFTOVERS_SHOWN, leftovers

    count = len(leftovers(out))
    if count > LEFTOVERS_SHOWN:
        say(f"  {out} has {count} partial or replaced folders; `softarm clean {out}` lists them")


def _verify(args: argparse.Namespace) -> int:
    from ...outdir import require_complete
    from ..acceptance import all_passed, format_results, summary_line
    from ..runs import verify

    require_complete(args.directory)
    results = verify(args.directory)
    print(format_results(results))
    print(summary_line(results, strict=args.strict))
    return EXIT_OK if all_passed(results, strict=args.strict) else EXIT_FAILED


def _plot(args: argparse.Namespace) -> int:
    from ...outdir import record_written, require_complete
    from ..runs import draw_figures

    require_complete(args.directory, redrawn=(".png",))  # the figures are drawn anew from the tables
    paths = draw_figures(args.directory)
    record_written(args.directory, paths)  # the redrawn figures are the folder's now
    for path in paths:
        print(f"wrote {path}")
    return EXIT_OK


def _export_rows(args: argparse.Namespace) -> int:
    """``softarm export-rows DIR``: the files an interrupted run left out, from its kept rows."""
    from ..products import export_kept_rows

    for path in export_kept_rows(args.directory, draw=not args.no_figures, csv=args.csv):
        print(f"wrote {path}")
    return EXIT_OK


def _clean(args: argparse.Namespace) -> int:
    """``softarm clean DIR [--yes]``: the partial and replaced folders of DIR, listed or removed."""
    from ...outdir import clean

    lines = clean(args.directory, remove=args.yes)
    for line in lines:
        print(f"{'removed' if args.yes else 'found'} {line}")
    if not lines:
        print(f"{args.directory}: no partial or replaced folders")
    elif not args.yes:
        print(f"{len(lines)} folder(s); `softarm clean {args.directory} --yes` removes them")
    return EXIT_OK


def _renames(args: argparse.Namespace) -> dict[str, str] | None:
    """``--rename`` items as a mapping; None (after a message) when one is malformed."""
    rename = {}
    for item in args.rename:
        contract, sep, name = item.partition("=")
        if not sep or not contract or not name:
            print(
                f"softarm {args.command}: --rename {item!r} must look like CONTRACT=FMU_NAME", file=sys.stderr
            )
            return None
        rename[contract] = name
    return rename


def _check(args: argparse.Namespace) -> int:
    from ...problems import Problem
    from ..qualify import scenario_entry
    from ..qualify.levels import runnable_problems
    from .api import check

    rename = _renames(args)
    if rename is None:
        return EXIT_USAGE
    if args.scenario is not None:
        rename = {**scenario_entry(args.scenario, args.role)[1], **rename}
    report = check(args.fmu, args.role, rename or None)
    # names and units are not enough: the FMU must load and initialise here; the verdict line comes last
    cannot_run = runnable_problems(args.fmu) if args.fmu.is_file() else []
    report = report.adding([Problem("binary", "cannot run", line) for line in cannot_run])
    print(report.format())
    return EXIT_OK if report.ok else EXIT_FAILED


def _qualify(args: argparse.Namespace) -> int:
    from ...stopping import StopSignals
    from ..qualify import qualify

    rename = _renames(args)
    if rename is None:
        return EXIT_USAGE

    def show(check: object) -> None:
        print(f"{check.verdict:4} {check.id}: {check.value} {check.why}"[:200], flush=True)

    # SIGTERM and SIGHUP stop it as Ctrl-C does (every FMU runs in a child process, which is killed; the
    # earlier report stays): at once, wherever the main thread waits
    with StopSignals() as signals, signals.raising():
        result = qualify(
            args.fmu,
            args.role,
            args.report,
            scenario=args.scenario,
            rename=rename,
            only=args.only,
            skip=args.skip,
            tolerance=args.tolerance,
            progress=show,
        )
    failed = [c.id for c in result.checks if c.failed]
    print(
        f"{len(result.checks)} checks, {len(failed)} failed: {', '.join(failed) or 'none'}; "
        f"report {result.paths['html']}"
    )
    return EXIT_FAILED if failed else EXIT_OK


def _cross_check(args: argparse.Namespace) -> int:
    """``softarm cross-check OUT``: the vendor folder, one line per import, how to validate it."""
    from .api import cross_check

    folder = cross_check(args.out, fmu_dir=args.fmus, stop=args.stop)
    for entry in folder.entries:
        if entry.result is not None:
            print(f"{entry.result:6} {entry.label} ({folder.importer} {folder.importer_version})")
    ran = [e for e in folder.entries if e.result is not None]
    print(
        f"wrote {folder.path}: {len(folder.entries)} FMU folders, {len(ran)} imports here, "
        f"{len(folder.failed)} failed; check it with "
        f"`python -m fmpy.cross_check.validate_vendor_repo {folder.path}`"
    )
    return EXIT_FAILED if folder.failed else EXIT_OK


def _linearize(args: argparse.Namespace) -> int:
    """``softarm linearize``: the point from the options, the linearisation printed (and --json)."""
    import json

    from ...system import parse_value
    from .api import linearize

    def usage(message: str) -> int:
        print(f"softarm linearize: {message}", file=sys.stderr)
        return EXIT_USAGE

    if (args.results is None) != (args.time is None):
        return usage("--results DIR and --time T go together (the time of that folder's run)")
    if args.results is not None and (args.state or args.pressures or args.tau_ext):
        return usage("give the point either as --state/--pressures/--tau-ext or as --results with --time")
    parameters = {}
    for item in args.overrides:
        name, sep, text = item.partition("=")
        if not sep or not name.strip() or not text.strip():
            return usage(f"--set {item!r} must look like PARAM=VALUE")
        key = name.strip().removeprefix("plant.")  # m2 and plant.m2 are the same parameter
        if key in parameters:
            return usage(f"--set {key} is given twice: give it once")
        parameters[key] = parse_value(text)
    result = linearize(
        args.state,
        args.pressures,
        tau_ext=args.tau_ext,
        run=args.results,
        time=args.time,
        set=parameters,
        fmu=args.fmu,
    )
    print(result)
    if args.json is not None:
        args.json.write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return EXIT_OK


def _env(args: argparse.Namespace) -> int:
    from ...hostenv import format_host_environment

    print(format_host_environment(), end="")
    return EXIT_OK


def _export_ssp(args: argparse.Namespace) -> int:
    from ..ssp import export_ssp

    system, _ = _prepared_system(args.scenario, args.overrides, args=args)
    if args.native:
        from ..native import use_native

        system = use_native(system)
    transformed: list[str] = []
    path = export_ssp(system, args.out, transformed=transformed)
    print(f"wrote {path}")
    if transformed:
        # libcosim and Ecos apply ssc:LinearTransformation (tests/interop/test_ssp_transformations.py);
        # a host that ignores the element runs these connections unconverted
        print(
            f"softarm export-ssp: warning: {len(transformed)} connection(s) convert units or transform "
            'values; each is written as one ssc:LinearTransformation with suppressUnitConversion="true". '
            "libcosim and Ecos apply it; fmpy.ssp.simulate_ssp ignores it and would run them wrong:",
            file=sys.stderr,
        )
        for line in transformed:
            print(f"  {line}", file=sys.stderr)
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    from .api import scenarios

    found = scenarios()
    width = max(map(len, found), default=0)
    for name, description in found.items():
        print(f"{name:<{width}}  {description}")
    return EXIT_OK


def _params(args: argparse.Namespace) -> int:
    from ...interface import range_text
    from .api import parameters

    def missing(value: object) -> bool:  # None, or NaN (pandas' missing): not declared
        return value is None or (isinstance(value, float) and value != value)

    def shown(value: object) -> str:
        if missing(value):
            return ""
        return f"{value:g}" if isinstance(value, float) else str(value)

    rows = [("NAME", "VALUE", "UNIT", "RANGE", "DESCRIPTION")]
    for name, row in parameters(args.scenario).iterrows():
        low, high = (None if missing(row[k]) else float(row[k]) for k in ("min", "max"))
        span = range_text(low, high)
        rows.append((str(name), shown(row["value"]), shown(row["unit"]), span, shown(row["description"])))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(f"{c:<{w}}" for c, w in zip(r[:4], widths, strict=True)) + f"  {r[4]}")
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from .sweep_cli import sweep_command

    return sweep_command(args)


if __name__ == "__main__":
    raise SystemExit(main())
