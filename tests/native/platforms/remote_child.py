"""One bad FMI call sequence of ``tests/fmus/call_sequence_child.py`` on a platform's binary, made by the
C host compiled for that platform (``fmu_host --calls``, under Wine or qemu-user where needed).

``python remote_child.py host.json FMU OTHER_FMU CASE`` runs the child's ``main()`` unchanged, with its
``Instance`` class replaced by :class:`RemoteInstance`, whose ``slave`` forwards each of fmpy's
``FMU2Slave`` calls the cases make to the C host, one line each, and raises fmpy's
``FMICallException`` where fmpy would (a status worse than fmi2Warning). The case functions, the
report and its checks are therefore the same as for the FMU loaded through fmpy on linux64; the instances
live in the one C host process, which must exit normally afterwards. host.json: ``{"platform",
"argv" (launcher and host), "env", "windows", "workdir"}``.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import fmpy
from fmpy.fmi1 import FMICallException

CHILD = Path(__file__).resolve().parents[2] / "fmus" / "call_sequence_child.py"


class CHost:
    """The C host process of this case; every instance's calls go through it."""

    def __init__(self, config: dict[str, Any]) -> None:
        self.config = config
        self.proc = subprocess.Popen(
            [*config["argv"], "--calls"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=config["env"],
            text=True,
            bufsize=1,
        )
        self.logs: dict[str, list[tuple[int, str]]] = {}
        self.unzipped: dict[str, Path] = {}
        self.slots = 0  # FMU state slots handed out (slot 0 never is: a slot number is never falsy)

    def new_slot(self) -> int:
        """A fresh FMU state slot of the host (slots are shared by its instances, as pointers are)."""
        self.slots += 1
        return self.slots

    def path(self, path: Path) -> str:
        """``path`` as the host sees it (Wine maps the Unix root to drive Z:)."""
        return "Z:" + str(path).replace("/", "\\") if self.config["windows"] else str(path)

    def binary(self, fmu: str, identifier: str) -> Path:
        """The platform's binary of ``fmu``, unzipped once per process."""
        if fmu not in self.unzipped:
            folder = Path(self.config["workdir"]) / f"fmu{len(self.unzipped)}"
            with zipfile.ZipFile(fmu) as archive:
                archive.extractall(folder)
            self.unzipped[fmu] = folder
        suffix = ".dll" if self.config["windows"] else ".so"
        return self.unzipped[fmu] / "binaries" / self.config["platform"] / f"{identifier}{suffix}"

    def ask(self, *fields: object) -> list[str]:
        """Send one command; file the messages logged during it; return the answer's fields."""
        self.proc.stdin.write("\t".join(map(str, fields)) + "\n")
        self.proc.stdin.flush()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"the C host ended during {fields[:2]} (exit {self.proc.wait()})")
            parts = line.rstrip("\r\n").split("\t")
            if parts[0] == "log":
                self.logs.setdefault(parts[1], []).append((int(parts[2]), parts[3] if len(parts) > 3 else ""))
            elif parts[0] == "=":
                return parts[1:]

    def close(self) -> int:
        """End the host; its exit status."""
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        return self.proc.wait(timeout=600)


class RemoteSlave:
    """fmpy's ``FMU2Slave`` calls of the cases, made by the C host on one instance."""

    def __init__(self, host: CHost, name: str) -> None:
        self.host, self.name = host, name

    def _status(self, function: str, *fields: object) -> list[str]:
        answer = self.host.ask(*fields)
        status = int(answer[0])
        if status > 1:  # fmpy raises for a status worse than fmi2Warning
            raise FMICallException(function=function, status=status)
        return answer[1:]

    def setupExperiment(self, startTime: float = 0.0, **_: Any) -> None:
        self._status("fmi2SetupExperiment", "setup", self.name, repr(float(startTime)))

    def enterInitializationMode(self) -> None:
        self._status("fmi2EnterInitializationMode", "enter", self.name)

    def exitInitializationMode(self) -> None:
        self._status("fmi2ExitInitializationMode", "exit", self.name)

    def terminate(self) -> None:
        self._status("fmi2Terminate", "terminate", self.name)

    def reset(self) -> None:
        self._status("fmi2Reset", "reset", self.name)

    def freeInstance(self) -> None:
        self._status("fmi2FreeInstance", "free", self.name)

    def doStep(self, currentCommunicationPoint: float, communicationStepSize: float, **_: Any) -> None:
        t, h = repr(float(currentCommunicationPoint)), repr(float(communicationStepSize))
        self._status("fmi2DoStep", "dostep", self.name, t, h)

    def _get(self, kind: str, vrs: list[int]) -> list[str]:
        return [self._status(f"fmi2Get{kind.capitalize()}", f"get{kind}", self.name, vr)[0] for vr in vrs]

    def getReal(self, vr: list[int]) -> list[float]:
        return [float(v) for v in self._get("real", vr)]

    def getInteger(self, vr: list[int]) -> list[int]:
        return [int(v) for v in self._get("integer", vr)]

    def getBoolean(self, vr: list[int]) -> list[bool]:
        return [v != "0" for v in self._get("boolean", vr)]

    def getString(self, vr: list[int]) -> list[bytes | None]:
        return [None if v == "-" else bytes.fromhex(v) for v in self._get("string", vr)]

    def _set(self, kind: str, vrs: list[int], values: list[str]) -> None:
        for vr, value in zip(vrs, values, strict=True):
            self._status(f"fmi2Set{kind.capitalize()}", f"set{kind}", self.name, vr, value)

    def setReal(self, vr: list[int], value: list[float]) -> None:
        self._set("real", vr, [repr(float(v)) for v in value])

    def setInteger(self, vr: list[int], value: list[int]) -> None:
        self._set("integer", vr, [str(int(v)) for v in value])

    def setBoolean(self, vr: list[int], value: list[bool]) -> None:
        self._set("boolean", vr, [str(int(bool(v))) for v in value])

    def setString(self, vr: list[int], value: list[str]) -> None:
        self._set("string", vr, [str(v).encode().hex() for v in value])

    # FMU states: slot numbers in the host
    def getFMUstate(self) -> int:
        slot = self.host.new_slot()
        self._status("fmi2GetFMUstate", "getstate", self.name, slot)
        return slot

    def setFMUstate(self, state: int) -> None:
        self._status("fmi2SetFMUstate", "setstate", self.name, state)

    def freeFMUstate(self, state: int) -> None:
        self._status("fmi2FreeFMUstate", "freestate", self.name, state)

    def serializeFMUstate(self, state: int) -> bytes:
        (blob,) = self._status("fmi2SerializeFMUstate", "serialize", self.name, state)
        return bytes.fromhex(blob)

    def deSerializeFMUstate(self, serializedState: bytes, state: int | None = None) -> int:
        slot = self.host.new_slot() if state is None else state
        self._status("fmi2DeSerializeFMUstate", "deserialize", self.name, slot, bytes(serializedState).hex())
        return slot


def remote_instance_class(child: Any, host: CHost) -> type:
    """The child's ``Instance`` with its slave in the C host (same log, calls, start and run)."""

    class RemoteInstance(child.Instance):
        def __init__(self, path: str, name: str, guid: str | None = None) -> None:
            self.md = fmpy.read_model_description(path)
            self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
            identifier = self.md.coSimulation.modelIdentifier
            self.log = host.logs.setdefault(name, [])
            self.log.clear()  # a name used again is a new instance
            binary = host.binary(path, identifier)
            uri = (binary.parents[2] / "resources").as_uri()
            if host.ask("fmu", name, identifier, host.path(binary), uri) != ["0"]:
                raise RuntimeError(f"the C host cannot load {binary}")
            self.slave = RemoteSlave(host, name)
            if host.ask("instantiate", name, guid or self.md.guid) != ["ok"]:
                raise Exception("Failed to instantiate model")  # fmpy's message when it gets NULL

    return RemoteInstance


def main() -> int:
    config = json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))
    spec = importlib.util.spec_from_file_location("call_sequence_child", CHILD)
    child = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(child)
    host = CHost(config)
    child.Instance = remote_instance_class(child, host)
    sys.argv = [str(CHILD), *sys.argv[2:]]
    try:
        child.main()
    finally:
        status = host.close()
    if status != 0:
        print(f"the C host exited with {status}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
