"""The machine's C toolchain, as the engine (its compiled stepping loop) and the FMU builds find it."""

from __future__ import annotations

import os
import shutil

__all__ = ["c_compiler"]


def c_compiler() -> str | None:
    """The C compiler of this machine: ``$CC``, else ``cc``, else ``gcc`` on PATH; ``None`` without one."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name:
            path = shutil.which(name)
            if path is not None:
                return path
    return None
