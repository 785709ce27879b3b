"""The platforms the native FMUs carry a binary for, and the compiler that builds each one.

Three platforms, each a folder of ``binaries/``:

- ``linux64``: Linux on x86-64, compiled with the machine's C compiler (``$CC``, ``cc``, ``gcc``) on an
  x86-64 machine, else with the cross compiler ``x86_64-linux-gnu-gcc``;
- ``win64``: 64-bit Windows, cross-compiled with mingw-w64 (``x86_64-w64-mingw32-gcc``). libgcc is linked
  statically, so that the DLL imports nothing but ``KERNEL32.dll`` and ``msvcrt.dll``;
- ``aarch64-linux``: Linux on 64-bit ARM. FMI 2.0 names no ARM platform: this is the folder name FMI 3.0
  defines (``<arch>-<sys>``), which the Modelica Reference-FMUs' ARM builds also use in their FMI 2.0 FMUs.
  Compiled with ``aarch64-linux-gnu-gcc`` (or the machine's compiler on an ARM machine).

Every platform is compiled with ``-ffp-contract=off`` (:data:`fmus.native_build.CFLAGS`): aarch64 has a
fused multiply-add instruction that GCC would otherwise use, and the results would no longer round as
Python's do. A platform whose compiler is missing is skipped by the build (one line says so).
"""

from __future__ import annotations

import platform as _platform
import shutil
from dataclasses import dataclass

from ..orchestrator.toolchain import c_compiler

__all__ = ["PLATFORMS", "Platform", "UnknownPlatformError", "platform_compiler", "select_platforms"]

#: link flags of an ELF shared library: every symbol resolved at link time (libc and libm, nothing else),
#: calls inside the library bound to the library's own functions
_ELF_FLAGS = ("-fPIC", "-Wl,-Bsymbolic", "-Wl,-z,defs")


@dataclass(frozen=True)
class Platform:
    """One platform of the native FMUs.

    Attributes
    ----------
    name
        The folder in ``binaries/`` (``linux64``, ``win64``, ``aarch64-linux``).
    system
        The operating system (:func:`platform.system`: ``Linux``, ``Windows``).
    machines
        Values of :func:`platform.machine` of machines whose own C compiler builds for this platform.
    cross_compilers
        Cross compilers that build for it on any machine, in order of preference.
    suffix
        The shared library's file suffix (``.so``, ``.dll``).
    link_flags
        Flags of this platform's compiler on top of the common ones.
    package
        The Debian package that installs the cross compiler (named when it is missing).
    fmi3_tuple
        The folder of ``binaries/`` in an FMI 3.0 FMU (FMI 3.0's platform tuple ``<arch>-<sys>``:
        ``x86_64-linux``, ``x86_64-windows``, ``aarch64-linux``).
    """

    name: str
    system: str
    machines: tuple[str, ...]
    cross_compilers: tuple[str, ...]
    suffix: str
    link_flags: tuple[str, ...]
    package: str
    fmi3_tuple: str = ""

    def binary_name(self, model_identifier: str, fmi3: bool = False) -> str:
        """Path of a model's binary inside the FMU: ``binaries/<platform>/<id><suffix>`` (FMI 3.0:
        ``binaries/<platform tuple>/...``)."""
        return f"binaries/{self.fmi3_tuple if fmi3 else self.name}/{model_identifier}{self.suffix}"


PLATFORMS = (
    Platform(
        "linux64",
        "Linux",
        ("x86_64", "amd64"),
        ("x86_64-linux-gnu-gcc",),
        ".so",
        _ELF_FLAGS,
        "gcc",
        "x86_64-linux",
    ),
    # -static: libgcc (and winpthreads, were it needed) inside the DLL; msvcrt stays the system's DLL;
    # -s: without the static libraries' debug sections (a quarter of the size)
    Platform(
        "win64",
        "Windows",
        (),
        ("x86_64-w64-mingw32-gcc",),
        ".dll",
        ("-static-libgcc", "-static", "-s"),
        "gcc-mingw-w64-x86-64",
        "x86_64-windows",
    ),
    Platform(
        "aarch64-linux",
        "Linux",
        ("aarch64", "arm64"),
        ("aarch64-linux-gnu-gcc",),
        ".so",
        _ELF_FLAGS,
        "gcc-aarch64-linux-gnu",
        "aarch64-linux",
    ),
)


class UnknownPlatformError(ValueError):
    """A platform name that is none of :data:`PLATFORMS`."""


def select_platforms(names: tuple[str, ...] | list[str] | None) -> tuple[Platform, ...]:
    """The platforms named (default: all), in the order of :data:`PLATFORMS`.

    Raises
    ------
    UnknownPlatformError
        A name is not one of ``linux64``, ``win64``, ``aarch64-linux``.
    """
    if names is None:
        return PLATFORMS
    known = {p.name: p for p in PLATFORMS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UnknownPlatformError(
            f"unknown platform {', '.join(map(repr, unknown))}: the native FMUs are built for "
            f"{', '.join(known)}"
        )
    return tuple(p for p in PLATFORMS if p.name in names)


def platform_compiler(target: Platform) -> str | None:
    """The compiler that builds for ``target`` on this machine, or ``None`` if there is none.

    The machine's own compiler (:func:`orchestrator.toolchain.c_compiler`) when the machine is of the
    platform's architecture and runs its system (Linux), else the first of the cross compilers on PATH.
    """
    if _platform.machine().lower() in target.machines and _platform.system() == target.system:
        native = c_compiler()
        if native is not None:
            return native
    for name in target.cross_compilers:
        path = shutil.which(name)
        if path is not None:
            return path
    return None
