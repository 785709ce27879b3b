"""The ``softarm`` command: build the FMUs, run scenarios, check FMUs, verify and plot results."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from orchestrator.acceptance import AcceptanceError
from orchestrator.errors import OrchestratorError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``softarm`` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.handler(args)
    except (OrchestratorError, AcceptanceError) as exc:
        print(f"softarm {args.command}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a path that cannot be read or written: the message names it
        print(f"softarm {args.command}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"softarm {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _parser() -> argparse.ArgumentParser:
    from orchestrator.study import scenario_names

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
    p.set_defaults(handler=_run)

    p = sub.add_parser("verify", help="compute the acceptance checks AC1-AC10 (SPEC S9) of a result folder")
    p.add_argument("directory", type=Path)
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


# --------------------------------------------------------------------------------- commands
def _build(args: argparse.Namespace) -> int:
    from fmus.build import build_all
    from orchestrator.study import default_fmu_dir

    for fmu in build_all(args.out or default_fmu_dir()):
        print(f"built {fmu}")
    return EXIT_OK


def _prepared_system(
    scenario: str | None, overrides: list[str], plant: Path | None = None, controller: Path | None = None
):
    from orchestrator.study import default_fmu_dir, load_scenario, stale_fmus
    from orchestrator.system import apply_overrides, replace_fmu

    fmu_dir = default_fmu_dir()
    system, label = load_scenario(scenario, fmu_dir)
    for role, path in (("plant", plant), ("controller", controller)):
        if path is not None:
            system = replace_fmu(system, role, path.resolve())
    system = apply_overrides(system, overrides)
    stale = stale_fmus(system, fmu_dir)
    if stale:
        from fmus.build import build_all

        names = ", ".join(p.name for p in stale)
        print(
            f"building the FMUs into {fmu_dir} (missing or older than their source: {names})", file=sys.stderr
        )
        build_all(fmu_dir)
    return system, label


def _run(args: argparse.Namespace) -> int:
    from orchestrator.study import COMPANIONS, prepare_output_folder, run_scenario

    system, label = _prepared_system(args.scenario, args.overrides, args.plant, args.controller)
    runs = [(system, label, args.out)]
    if label in COMPANIONS and not args.no_companion:
        twin = COMPANIONS[label]
        companion, _ = _prepared_system(
            twin.scenario, [*args.overrides, *twin.overrides], args.plant, args.controller
        )
        twin_label = (
            twin.scenario if twin.directory == twin.scenario else f"{twin.scenario} ({twin.directory})"
        )
        runs.append((companion, twin_label, args.out / twin.directory))
    # every folder cleared (and checked writable) before the first run: a failure leaves no older files;
    # so is every companion folder this run does not write, which an older run's figures would use
    written = {out for _, _, out in runs}
    stale = [args.out / c.directory for c in COMPANIONS.values() if (args.out / c.directory).is_dir()]
    for out in [*written, *(folder for folder in stale if folder not in written)]:
        prepare_output_folder(out)
    _print_unconnected(system)
    # the reference run first: run A's figures then include the q^A - q^B figure
    for run_system, run_label, out in reversed(runs):
        print(
            f"running {run_label} ({run_system.experiment.stop - run_system.experiment.start:g} s, "
            f"{run_system.experiment.algorithm}) into {out}",
            file=sys.stderr,
        )
        outcome = run_scenario(run_system, out, run_label, progress=_progress_bar(), draw=not args.no_figures)
        rows = len(outcome.results)
        print(
            f"  {rows} rows, stepping {outcome.results.wall_time:.2f} s wall; wrote "
            f"{', '.join(p.name for p in outcome.files)}",
            file=sys.stderr,
        )
        shown = set() if outcome.error is None else {str(m) for m in outcome.error.log}
        _print_messages([m for m in outcome.results.messages if m not in shown], out)
        if outcome.error is not None:
            kind = "interrupted" if outcome.results.status == "interrupted" else "failed"
            print(f"softarm run: {run_label} {kind}: {outcome.error}", file=sys.stderr)
            data = outcome.results.data
            kept = (
                f"the {rows} rows recorded, t = {data[0, 0]:.9g} ... {data[-1, 0]:.9g} s, are in {out}"
                if rows
                else f"no row was recorded; {out} holds the metadata"
            )
            print(f"  {kept}", file=sys.stderr)
            return EXIT_INTERRUPTED if kind == "interrupted" else EXIT_FAILED
    return EXIT_OK


#: FMU log lines printed after a run (all of them are in metadata.json)
_MESSAGES_SHOWN = 10


def _print_unconnected(system: object) -> None:
    """One line naming the inputs that no connection drives (held at their start values)."""
    from orchestrator.study import unconnected_inputs

    names = [f"{inst}.{name}" for inst, held in unconnected_inputs(system).items() for name in held]
    if names:
        listed = ", ".join(names[:_MESSAGES_SHOWN]) + (", ..." if len(names) > _MESSAGES_SHOWN else "")
        print(f"  {len(names)} input(s) not connected, held at their start values: {listed}", file=sys.stderr)


def _print_messages(messages: Sequence[str], out: Path) -> None:
    """The warnings and errors the FMUs logged, so that a clipped or clamped run does not pass unseen."""
    if not messages:
        return
    print(f"  the FMUs logged {len(messages)} warning(s) or error(s):", file=sys.stderr)
    for line in messages[:_MESSAGES_SHOWN]:
        print(f"    {line}", file=sys.stderr)
    if len(messages) > _MESSAGES_SHOWN:
        print(f"    ... all {len(messages)} are in {out / 'metadata.json'}", file=sys.stderr)


def _verify(args: argparse.Namespace) -> int:
    from orchestrator.acceptance import format_results
    from orchestrator.study import verify

    results = verify(args.directory)
    print(format_results(results))
    return EXIT_OK if all(r.passed for r in results) else EXIT_FAILED


def _plot(args: argparse.Namespace) -> int:
    from orchestrator.study import draw_figures

    for path in draw_figures(args.directory):
        print(f"wrote {path}")
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from orchestrator.contract import check_fmu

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
    from orchestrator.hostenv import format_host_environment

    print(format_host_environment(), end="")
    return EXIT_OK


def _export_ssp(args: argparse.Namespace) -> int:
    from orchestrator.ssp import export_ssp

    system, _ = _prepared_system(args.scenario, args.overrides)
    path = export_ssp(system, args.out)
    print(f"wrote {path}")
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from orchestrator.sweep.cli import sweep_command

    return sweep_command(args)


def _progress_bar(width: int = 30) -> Callable[[int, int, float], None]:
    """Progress on stderr once a run has taken more than a second: a bar on a terminal, else quarters."""
    started = time.perf_counter()
    tty = sys.stderr.isatty()
    shown = {"drawn": False, "quarter": 0}

    def update(k: int, n: int, t: float) -> None:
        if not shown["drawn"] and (time.perf_counter() - started < 1.0 or k >= n):
            return  # short runs show no progress at all
        shown["drawn"] = True
        fraction = k / max(n, 1)
        if tty:
            done = int(width * fraction)
            print(
                f"\r  [{'#' * done}{'.' * (width - done)}] {100 * fraction:5.1f} %  t = {t:9.3f} s",
                end="\n" if k >= n else "",
                file=sys.stderr,
                flush=True,
            )
        elif int(4 * fraction) > shown["quarter"]:
            shown["quarter"] = int(4 * fraction)
            print(f"  {100 * fraction:3.0f} %  t = {t:.3f} s", file=sys.stderr, flush=True)

    return update


if __name__ == "__main__":
    raise SystemExit(main())
