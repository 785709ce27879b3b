"""``softarm sweep DESCRIPTION --out DIR``: the command's handler (imported lazily by ``softarm``)."""

from __future__ import annotations

import argparse
import sys

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def sweep_command(args: argparse.Namespace) -> int:
    """Check the description, run the sweep, print the summary; the exit status."""
    from ..sweep.runner import SweepNotStartedError
    from .api import sweep_outcome

    # options that exclude each other: a usage error in the command's words (the API refuses them too)
    if args.workers is not None and args.workers < 1:
        print(f"softarm sweep: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return EXIT_USAGE
    if args.serial and (args.scheduler or args.workers):
        print(
            "softarm sweep: --serial runs in this process; it takes no --scheduler or --workers",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.scheduler and args.workers:
        print(
            "softarm sweep: --workers sizes the local cluster; an external --scheduler has its own",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        outcome = sweep_outcome(
            args.description,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            serial=args.serial,
            resume=args.resume,
            draw=not args.no_figures,
            native=getattr(args, "native", False),
        )
    except SweepNotStartedError as exc:
        print(f"softarm sweep: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    done = outcome.ok + outcome.failed + outcome.lost
    print(
        f"softarm sweep: {done} of {outcome.total} samples in the table: {outcome.ok} ok, {outcome.failed} "
        f"failed, {outcome.lost} lost; {outcome.not_run} not run",
        file=sys.stderr,
    )
    failed = outcome.frame[outcome.frame["status"] != "ok"]
    for _, row in failed.head(10).iterrows():
        print(f"  sample {row['sample']}: {row['status']}: {row['error']}", file=sys.stderr)
    if len(failed) > 10:
        print(f"  ... all {len(failed)} are in {outcome.out_dir / 'samples.csv'}", file=sys.stderr)
    print(f"  wrote {', '.join(p.name for p in outcome.files)} into {outcome.out_dir}", file=sys.stderr)
    if outcome.interrupted:
        print(
            f"softarm sweep: interrupted: {outcome.not_run} sample(s) not run; "
            f"`softarm sweep {args.description} --out {args.out} --resume` runs them",
            file=sys.stderr,
        )
    return {"ok": EXIT_OK, "failed": EXIT_FAILED, "interrupted": EXIT_INTERRUPTED}[outcome.status]
