"""The program of a run's own process, ``python -m softarm.orchestrator.run_process``.

:class:`orchestrator.runner.RunProcess` starts it; it imports what a run needs, waits for its job on
stdin and runs it (:func:`orchestrator.runner.child_main`).

The cyclic garbage collector is off while the process imports: numpy, fmpy, softarm and matplotlib
leave some 130 000 objects it tracks, and each of its collections during the imports and the figures
walks a growing share of them (about a sixth of the imports' CPU time, a tenth of the figures'). Once
the job has come, :func:`orchestrator.runner.child_main`
freezes what was imported (:func:`gc.freeze`: never walked again) and turns the collector back on, so
that a long run's garbage is collected as in any process.
"""

from __future__ import annotations

import gc
import os
import sys


def main() -> None:
    """Run the job, then end without the interpreter's teardown (the exit status: the child's)."""
    gc.disable()
    from .runner import child_main

    status = child_main()
    # the run's files are written, made durable and reported (the FMUs freed, their unpacked copies
    # removed): the interpreter's teardown (every module freed, matplotlib's and numpy's among them)
    # would only delay the parent, which waits for this process to end
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    main()
