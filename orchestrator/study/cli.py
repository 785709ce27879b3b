"""The ``softarm`` command: build the FMUs, run scenarios, check FMUs, verify and plot results."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from softarm.orchestrator.errors import OrchestratorError  # numpy-free: a fast --help
from softarm.orchestrator.study.errors import AcceptanceError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``softarm`` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return EXIT_USAGE
    try:
        with contextlib.ExitStack() as stack:
            _ssp_folder(args, stack)
            return args.handler(args)
    except (OrchestratorError, AcceptanceError) as exc:
        # one line per problem (a preflight or form check lists every problem it found)
        for line in getattr(exc, "problems", None) or (str(exc),):
            print(f"softarm {args.command}: {line}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a path that cannot be read or written: the message names it
        print(f"softarm {args.command}: {exc}", file=sys.stderr)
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


def _parser() -> argparse.ArgumentParser:
    from softarm.orchestrator.study.runs import scenario_names

    parser = argparse.ArgumentParser(
        prog="softarm",
        description="FMI co-simulation of a soft robot arm: adaptive position and kernel-based "
        "stiffness control.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("build", help="build SoftArmPlant.fmu, SoftArmController.fmu and TorquePulse.fmu")
    p.add_argument("--out", type=Path, default=None, help="destination folder (default: fmus/)")
    p.set_defaults(handler=_build)

    p = sub.add_parser("run", help="run a scenario and write results, exchange.csv, metadata and figures")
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
    _ssp_options(p)
    p.set_defaults(handler=_run)

    p = sub.add_parser("verify", help="compute the acceptance checks AC1-AC10 (SPEC S9) of a result folder")
    p.add_argument("directory", type=Path, help="a result folder of `softarm run` (or exchange.csv files)")
    p.add_argument(
        "--strict",
        action="store_true",
        help="demand the paper's full set: a check that cannot apply to the run (N/A) counts as a failure",
    )
    p.set_defaults(handler=_verify)

    p = sub.add_parser("plot", help="redraw the figures of a result folder from its exchange.csv")
    p.add_argument("directory", type=Path)
    p.set_defaults(handler=_plot)

    p = sub.add_parser("check", help="check a candidate FMU against the SoftArm contract (SPEC S12)")
    p.add_argument("fmu", type=Path)
    p.add_argument("--role", choices=("plant", "controller"), required=True)
    p.add_argument(
        "--rename",
        action="append",
        default=[],
        metavar="CONTRACT=FMU_NAME",
        help="the FMU's name for a contract variable; repeatable",
    )
    p.set_defaults(handler=_check)

    p = sub.add_parser("env", help="print the environment a non-Python FMI host needs for these FMUs")
    p.set_defaults(handler=_env)

    p = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive with its FMUs")
    p.add_argument("scenario", help="shipped scenario name or .toml file")
    p.add_argument("out", type=Path, help="the .ssp file to write")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="INSTANCE.PARAM=VALUE")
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
    p.set_defaults(handler=_sweep)
    return parser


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
    from softarm.fmus.build import build_all
    from softarm.orchestrator.study.runs import default_fmu_dir

    for fmu in build_all(args.out or default_fmu_dir()):
        print(f"built {fmu}")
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
    from softarm.orchestrator.study.preflight import prepare_system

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
    from softarm.orchestrator.runner import check_output
    from softarm.orchestrator.study.runs import COMPANIONS, RUN_FILES

    run_dirs = tuple(c.directory for c in COMPANIONS.values())
    check_output(args.out, args.jobs, RUN_FILES, run_dirs)  # before the preflight builds or loads anything
    from softarm.orchestrator.runner import start_processes, usable_cores
    from softarm.orchestrator.study.products import REF

    # the runs' processes start now, so that their start-up overlaps the checks below (runner.py)
    expected = 2 if (args.scenario or "default") in COMPANIONS and not args.no_companion else 1
    processes = start_processes(min(expected, args.jobs or usable_cores()), REF)
    try:
        return _run_checked(args, run_dirs, processes)
    finally:
        for process in processes:
            process.close()


def _run_checked(args: argparse.Namespace, run_dirs: tuple[str, ...], processes: list) -> int:
    from softarm.orchestrator.study.runs import COMPANIONS, RUN_FILES

    memo: dict = {}  # each FMU file checked once for the run and its companion
    system, label = _prepared_system(args.scenario, args.overrides, args.plant, args.controller, args, memo)
    runs = [(system, label, args.out)]
    if label in COMPANIONS and not args.no_companion:
        twin = COMPANIONS[label]
        companion, _ = _prepared_system(
            twin.scenario, [*args.overrides, *twin.overrides], args.plant, args.controller, args, memo
        )
        twin_label = (
            twin.scenario if twin.directory == twin.scenario else f"{twin.scenario} ({twin.directory})"
        )
        runs.append((companion, twin_label, args.out / twin.directory))
    # the runs go to a staging folder that replaces the target only when all are complete (runner.py)
    from softarm.orchestrator.runner import StudyRun, run_study
    from softarm.orchestrator.study.products import REF

    study = [StudyRun(s, lbl, "" if o == args.out else o.name) for s, lbl, o in runs]
    comparison = None
    if len(runs) > 1:
        twin = COMPANIONS[label]
        comparison = (twin.directory, *twin.figure)
    _print_unconnected(system)
    return run_study(
        study,
        args.out,
        jobs=args.jobs,
        draw=not args.no_figures,
        discard_previous=args.discard_previous,
        comparison=comparison,
        run_files=RUN_FILES,
        run_dirs=run_dirs,
        validate=False,  # the preflight has validated every FMU
        products=REF,  # exchange.csv, Figs 4-7 and the comparison figure
        processes=processes,
    )


def _print_unconnected(system: object) -> None:
    """One line naming the inputs that no connection drives (held at their start values)."""
    from softarm.orchestrator.console import MESSAGES_SHOWN
    from softarm.orchestrator.provenance import unconnected_inputs

    names = [f"{inst}.{name}" for inst, held in unconnected_inputs(system).items() for name in held]
    if names:
        listed = ", ".join(names[:MESSAGES_SHOWN]) + (", ..." if len(names) > MESSAGES_SHOWN else "")
        print(f"  {len(names)} input(s) not connected, held at their start values: {listed}", file=sys.stderr)


def _verify(args: argparse.Namespace) -> int:
    from softarm.orchestrator.outdir import require_complete
    from softarm.orchestrator.study.acceptance import all_passed, format_results, summary_line
    from softarm.orchestrator.study.runs import verify

    require_complete(args.directory)
    results = verify(args.directory)
    print(format_results(results))
    print(summary_line(results, strict=args.strict))
    return EXIT_OK if all_passed(results, strict=args.strict) else EXIT_FAILED


def _plot(args: argparse.Namespace) -> int:
    from softarm.orchestrator.outdir import require_complete
    from softarm.orchestrator.study.runs import draw_figures

    require_complete(args.directory)
    for path in draw_figures(args.directory):
        print(f"wrote {path}")
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from softarm.orchestrator.study.contract import check_fmu

    rename = {}
    for item in args.rename:
        contract, sep, name = item.partition("=")
        if not sep or not contract or not name:
            print(f"softarm check: --rename {item!r} must look like CONTRACT=FMU_NAME", file=sys.stderr)
            return EXIT_USAGE
        rename[contract] = name
    report = check_fmu(args.fmu, args.role, rename or None)
    print(report.format())
    return EXIT_OK if report.ok else EXIT_FAILED


def _env(args: argparse.Namespace) -> int:
    from softarm.orchestrator.hostenv import format_host_environment

    print(format_host_environment(), end="")
    return EXIT_OK


def _export_ssp(args: argparse.Namespace) -> int:
    from softarm.orchestrator.study.ssp import export_ssp

    system, _ = _prepared_system(args.scenario, args.overrides, args=args)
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


def _sweep(args: argparse.Namespace) -> int:
    from softarm.orchestrator.study.sweep.cli import sweep_command

    return sweep_command(args)


if __name__ == "__main__":
    raise SystemExit(main())
