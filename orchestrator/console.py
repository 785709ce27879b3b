"""What a run prints on stderr: its progress, the connections that converted, the FMUs' messages."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

__all__ = ["MESSAGES_SHOWN", "print_conversions", "print_messages", "progress_bar"]

#: FMU log lines printed after a run (all of them are in metadata.json)
MESSAGES_SHOWN = 10


def print_conversions(conversions: Sequence[Mapping[str, object]]) -> None:
    """The connections that converted units or transformed values (also in units.json)."""
    if not conversions:
        return
    print(f"  {len(conversions)} connection(s) converted:", file=sys.stderr)
    for c in conversions:
        offset = f" {'-' if c['offset'] < 0 else '+'} {abs(c['offset']):.12g}" if c["offset"] else ""
        print(
            f"    {c['from']} [{c['from_unit']}] -> {c['input']} [{c['unit']}]: "
            f"y = {c['factor']:.12g} * x{offset}",
            file=sys.stderr,
        )


def print_messages(messages: Sequence[str], out: Path) -> None:
    """The warnings and errors the FMUs logged, so that a clipped or clamped run does not pass unseen."""
    if not messages:
        return
    print(f"  the FMUs logged {len(messages)} warning(s) or error(s):", file=sys.stderr)
    for line in messages[:MESSAGES_SHOWN]:
        print(f"    {line}", file=sys.stderr)
    if len(messages) > MESSAGES_SHOWN:
        print(f"    ... all {len(messages)} are in {out / 'metadata.json'}", file=sys.stderr)


def progress_bar(width: int = 30) -> Callable[[int, int, float], None]:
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
