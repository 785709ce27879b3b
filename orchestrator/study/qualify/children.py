"""The child processes of one qualification, all ended at once when it is stopped.

Every case and simulation of the battery runs in a child process, most of them a few at once from the
worker threads of a pool while the main thread waits. A Ctrl-C raises ``KeyboardInterrupt`` in the main
thread only; the workers would go on waiting for their children, up to their time-outs (a hung FMU:
minutes). So the processes are started through one :class:`Children`, and :meth:`Children.map` kills
every one of them as soon as the main thread is interrupted (and starts no more): the waits then end at
once.
"""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["Children", "Finished", "Stopped"]

_T = TypeVar("_T")
_R = TypeVar("_R")


class Stopped(KeyboardInterrupt):
    """A child process was to be started after the qualification was stopped."""


@dataclass(frozen=True)
class Finished:
    """How a child process ended.

    Attributes
    ----------
    output
        Its standard output and error, interleaved.
    status
        Its exit status (negative: the signal that ended it).
    hung
        It did not end within its time-out and was killed.
    """

    output: str
    status: int
    hung: bool


class Children:
    """Starts child processes, keeps the running ones, and kills them all on :meth:`kill`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running: set[subprocess.Popen[str]] = set()
        self._stopped = False

    def run(self, command: Sequence[str], timeout: float, env: Mapping[str, str] | None = None) -> Finished:
        """Run ``command`` to its end, at most ``timeout`` seconds (then it is killed).

        Raises
        ------
        Stopped
            :meth:`kill` was called before (nothing is started).
        """
        with self._lock:  # a kill() between the start and the registration would miss the process
            if self._stopped:
                raise Stopped("the qualification was stopped")
            child = subprocess.Popen(
                list(command),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                errors="replace",
                env=dict(env) if env is not None else None,
            )
            try:
                self._running.add(child)
            except BaseException:  # a Ctrl-C right after the start
                child.kill()
                child.wait()
                raise
        hung = False
        try:
            try:
                output, _ = child.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                child.kill()
                output, _ = child.communicate()
                hung = True
        except BaseException:  # a Ctrl-C while this thread waits: the process goes with it
            child.kill()
            child.wait()
            raise
        finally:
            with self._lock:
                self._running.discard(child)
        return Finished(output, child.returncode, hung)

    def kill(self) -> None:
        """Kill every running process and refuse to start more (idempotent)."""
        with self._lock:
            self._stopped = True
            for child in self._running:
                child.kill()

    def map(self, fn: Callable[[_T], _R], items: Iterable[_T], workers: int) -> list[_R]:
        """``[fn(item) for item in items]``, ``workers`` at once in threads; an interrupted wait (Ctrl-C)
        kills the processes of the calls in flight and cancels the others before it is raised again."""
        pool = ThreadPoolExecutor(max_workers=workers)
        try:
            futures = [pool.submit(fn, item) for item in items]
            return [f.result() for f in futures]
        except BaseException:
            self.kill()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
