"""Which slave an FMU file takes: :class:`~orchestrator.slaves.FMUSlave` for FMI 2.0,
:class:`~orchestrator.fmi3.FMI3Slave` for FMI 3.0, chosen by the ``fmiVersion`` its description declares."""

from __future__ import annotations

from pathlib import Path

from .fmi3 import FMI3Slave
from .interface import fmu_interface
from .slaves import FMUSlave

__all__ = ["FMI_VERSIONS", "fmu_slave"]

#: the FMI versions the master runs (co-simulation and model exchange)
FMI_VERSIONS = ("2.0", "3.0")


def fmu_slave(
    path: str | Path,
    name: str,
    *,
    validate: bool = True,
    logging_on: bool = True,
    max_log: int = 200,
    unpacked: str | Path | None = None,
) -> FMUSlave | FMI3Slave:
    """The slave of the co-simulation FMU at ``path`` (see the classes for the arguments; ``unpacked``:
    the folder it was unpacked into already, :func:`orchestrator.archive.unpack`).

    Raises
    ------
    FMULoadError
        The file is missing, not an FMU, of another FMI version, without co-simulation, or refused by
        the slave (validation problems, a clock it cannot activate ...).
    """
    options = {"validate": validate, "logging_on": logging_on, "max_log": max_log, "unpacked": unpacked}
    if fmu_interface(path).fmi3:
        return FMI3Slave(path, name, **options)
    return FMUSlave(path, name, **options)
