"""The process environment a non-Python FMI host needs to run the softarm FMUs (``softarm env``).

FMUs built by ``softarm build`` with a C compiler need none of this: their own binary
(``fmus/c/python_host/fmi2_python_host.c``) finds and starts Python itself. What follows holds for FMUs
that carry pythonfmu's binary (older builds, or a build without a C compiler).

The softarm FMUs are built with pythonfmu: their ``binaries/linux64/<id>.so`` embeds a CPython
interpreter but is **not linked** against ``libpython``, and the model code imports ``numpy`` and
``pythonfmu`` at instantiation. A Python host (fmpy, libcosimpy, ecospy) already has all of that loaded.
A native host (a C or C++ program such as fmusim, the FMU Compliance Checker, or a tool's own importer)
has not, and must be started with three variables set:

``LD_PRELOAD``
    The shared ``libpython`` of the interpreter the FMUs were built for (sysconfig ``LIBDIR`` +
    ``INSTSONAME``, e.g. ``/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0`` or, with pyenv,
    ``~/.pyenv/versions/3.11.7/lib/libpython3.11.so.1.0``). Without it ``dlopen`` of the FMU binary
    fails with an undefined ``Py*`` symbol. The interpreter must have been built with ``--enable-shared``
    (Debian's and pyenv's ``PYTHON_CONFIGURE_OPTS=--enable-shared`` builds are).
``PYTHONHOME``
    ``sys.base_prefix`` of that interpreter, so that the embedded interpreter finds its standard library
    (a virtual environment has no standard library of its own).
``PYTHONPATH``
    The site-packages directories of this interpreter (for a virtual environment: the environment's own),
    then any further directory holding ``numpy`` or ``pythonfmu``, then the entries of the current
    ``PYTHONPATH``. The FMUs bundle their own model code (``plant``, ``controller``, ``fmus``) in
    ``resources/``, which pythonfmu puts first on ``sys.path``; nothing of the repository is needed.

Typical use, from a shell with the project's virtual environment active::

    eval "$(softarm env)"
    fmusim --interface-type cs --output-file out.csv SoftArmPlant.fmu

or from Python, for a subprocess: ``subprocess.run(cmd, env=host_process_environment())``.

The exit of a native host is clean: ``softarm build`` repairs pythonfmu 0.7's double release at process
exit in the FMU binary (:mod:`fmus.unload_fix`). Known limitation of pythonfmu FMUs: FMUs importing
scipy can crash at process exit in native hosts, after all output is written; the softarm FMUs import
numpy only.
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import site
import sys
import sysconfig
from collections.abc import Iterable, Mapping
from pathlib import Path

__all__ = [
    "REQUIRED_MODULES",
    "HostEnvironmentError",
    "format_host_environment",
    "host_environment",
    "host_process_environment",
    "libpython_path",
    "python_path_entries",
]

#: third-party modules the FMU code imports inside the host (their folders must be on PYTHONPATH)
REQUIRED_MODULES = ("numpy", "pythonfmu")


class HostEnvironmentError(RuntimeError):
    """This interpreter cannot serve a native FMI host (no shared libpython, a module is missing)."""


def libpython_path() -> Path:
    """The shared ``libpython`` of the running interpreter.

    Looks for sysconfig ``INSTSONAME`` in sysconfig ``LIBDIR``, then in ``sys.base_prefix/lib`` and in
    ``LIBDIR/<MULTIARCH>`` (where Debian keeps it for some builds).

    Returns
    -------
    Path
        Absolute path of an existing file, e.g. ``.../lib/libpython3.11.so.1.0``.

    Raises
    ------
    HostEnvironmentError
        The interpreter was built without ``--enable-shared`` (``INSTSONAME`` names a static archive)
        or the shared library is not installed (Debian: ``apt-get install libpython3.11``).
    """
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if ".so" not in soname:
        raise HostEnvironmentError(
            f"{sys.executable} was built without a shared libpython (INSTSONAME = {soname!r}); "
            "native FMI hosts need one: use an interpreter configured with --enable-shared"
        )
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    candidates = [Path(libdir), Path(sys.base_prefix) / "lib"]
    if multiarch:
        candidates.append(Path(libdir) / multiarch)
    for folder in candidates:
        path = folder / soname
        if path.is_file():
            return path.resolve()
    tried = ", ".join(str(c / soname) for c in candidates)
    raise HostEnvironmentError(f"shared libpython {soname} of {sys.executable} not found (tried {tried})")


def python_path_entries(required: Iterable[str] = REQUIRED_MODULES) -> tuple[str, ...]:
    """The directories a native host's embedded interpreter needs on ``PYTHONPATH``, in order.

    Parameters
    ----------
    required
        Top-level modules that must be importable from these directories.

    Returns
    -------
    tuple of str
        Existing directories, without duplicates: site-packages (``site.getsitepackages()``, then the
        user site if enabled), the parent folder of each required module if not already listed, then the
        entries of the current ``PYTHONPATH``.

    Raises
    ------
    HostEnvironmentError
        A required module is not installed for this interpreter.
    """
    entries: list[str] = list(site.getsitepackages())
    if site.ENABLE_USER_SITE:
        entries.append(site.getusersitepackages())
    for name in required:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise HostEnvironmentError(f"module {name!r} is not installed for {sys.executable}")
        entries.append(str(Path(next(iter(spec.submodule_search_locations))).resolve().parent))
    entries.extend(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p)
    unique: list[str] = []
    for entry in entries:
        resolved = str(Path(entry).resolve())
        if Path(resolved).is_dir() and resolved not in unique:
            unique.append(resolved)
    return tuple(unique)


def host_environment() -> dict[str, str]:
    """The variables a native FMI host needs to load the softarm FMUs with this interpreter.

    Returns
    -------
    dict of str to str
        ``LD_PRELOAD``, ``PYTHONHOME`` and ``PYTHONPATH`` (see the module docstring). These replace,
        not extend, any values already set: a second libpython or another interpreter's
        site-packages in the host process would break the embedded interpreter.

    Raises
    ------
    HostEnvironmentError
        See :func:`libpython_path` and :func:`python_path_entries`.
    """
    return {
        "LD_PRELOAD": str(libpython_path()),
        "PYTHONHOME": str(Path(sys.base_prefix).resolve()),
        "PYTHONPATH": os.pathsep.join(python_path_entries()),
    }


def host_process_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """A complete environment for a host subprocess: ``base`` (default ``os.environ``) plus
    :func:`host_environment`.

    Parameters
    ----------
    base
        The environment to start from; not modified.

    Returns
    -------
    dict of str to str
        A new mapping, suitable for ``subprocess.run(..., env=...)``.
    """
    env = dict(os.environ if base is None else base)
    env.update(host_environment())
    return env


def format_host_environment(env: Mapping[str, str] | None = None) -> str:
    """Shell ``export`` lines for :func:`host_environment` (the output of ``softarm env``).

    Parameters
    ----------
    env
        The variables to format; default :func:`host_environment`.

    Returns
    -------
    str
        One ``export NAME=value`` line per variable (values shell-quoted), newline-terminated, so that
        ``eval "$(softarm env)"`` sets them in a POSIX shell.
    """
    env = host_environment() if env is None else env
    return "".join(f"export {name}={shlex.quote(value)}\n" for name, value in env.items())
