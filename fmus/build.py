"""Build the softarm FMUs with pythonfmu, repair their modelDescription.xml, give them our own binary.

pythonfmu 0.7 writes no InitialUnknowns, no units, no output dependencies and sets
``needsExecutionTool="true"`` (which some native hosts then refuse). :func:`build_fmu` post-processes the
archive until ``fmpy.validation.validate_fmu`` reports nothing. Its Linux binary is replaced by ours, the
Python-hosting binary (``fmus/c/python_host/fmi2_python_host.c`` with ``fmus/c/common/``, compiled here
with the system C compiler, GUID compiled in), which starts or reuses a Python interpreter itself; the
interpreter of this build is recorded in ``resources/softarm_python.txt``. The FMUs carry a Linux x86-64
binary only (``binaries/linux64``): pythonfmu's Windows DLL is removed, as nothing here builds or tests it.
Without a C compiler the FMU keeps pythonfmu's Linux binary, repaired against its double release at
process exit (:mod:`fmus.unload_fix`), and a warning says that native hosts then need ``softarm env``.
Usage: ``softarm build`` or ``python -m softarm.fmus.build`` (the native FMUs:
``softarm build --native`` or ``python -m softarm.fmus.native_build``).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.metadata
import importlib.util
import os
import subprocess
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from ..orchestrator.toolchain import c_compiler
from .c_sources import CALL_STATES_HEADER, COMMON_DIR, COMMON_SOURCE, PYTHON_HOST_SOURCE, call_states_header
from .unload_fix import BinaryPatchError, patch_unload_hook

#: the folder holding plant/, controller/, stimuli/ and fmus/: the checkout, or the installed ``softarm``
PACKAGE_ROOT = Path(__file__).resolve().parent.parent
#: environment variable naming the folder of the built FMUs (overrides the default below)
FMU_DIR_VARIABLE = "SOFTARM_FMU_DIR"
#: the file in resources/ naming the build's interpreter (read by the Python-hosting binary, precedence (b))
PYTHON_RECORD = "softarm_python.txt"

# SI base-unit exponents of every unit an FMU may declare (FMI 2.0 BaseUnit attributes)
BASE_UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
    "m": {"m": 1},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m/(rad.s)": {"kg": 1, "m": 2, "s": -3, "rad": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "Pa/s": {"kg": 1, "m": -1, "s": -3},
    "1/rad": {"rad": -1},
    "1/(N.rad)": {"kg": -1, "m": -1, "s": 2, "rad": -1},
    "kg.m/(N.s.rad)": {"s": 1, "rad": -1},
    "kg2.m2/(N.s.rad)": {"kg": 1, "m": 1, "s": 1, "rad": -1},
}
# order of the children of fmiModelDescription required by the FMI 2.0 schema
ELEMENT_ORDER = (
    "CoSimulation",
    "UnitDefinitions",
    "TypeDefinitions",
    "LogCategories",
    "DefaultExperiment",
    "VendorAnnotations",
    "ModelVariables",
    "ModelStructure",
)


class BuildError(RuntimeError):
    """An FMU could not be built or its model description could not be repaired."""


class NoCompilerWarning(UserWarning):
    """No C compiler: the FMU carries pythonfmu's binary, which needs ``softarm env`` in native hosts."""


@dataclass(frozen=True)
class FmuSpec:
    """What goes into one FMU: its wrapper module in ``fmus/`` and its class."""

    script: str
    class_name: str


FMUS = (
    FmuSpec("fmus/plant_fmu.py", "SoftArmPlant"),
    FmuSpec("fmus/controller_fmu.py", "SoftArmController"),
    FmuSpec("fmus/pulse_fmu.py", "TorquePulse"),
)
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "40.0", "stepSize": "0.001"}
#: the modules every FMU bundles: the FMI plumbing and wrappers, and the pure math they call
BUNDLED_FMU_MODULES = ("__init__.py", "slave_base.py", *(Path(spec.script).name for spec in FMUS))
BUNDLED_PACKAGES = ("plant", "controller", "stimuli")
#: prefix of the package name under which an FMU bundles its code in resources/
BUNDLE_PREFIX = "softarm_fmu_"


#: the module an FMU's binary executes (resources/slavemodule.txt names it): the class, nothing else
ENTRY_MODULE = '''"""Entry module of the {model} FMU (written by `softarm build`)."""

from {bundle}.fmus.{wrapper} import {model}

__all__ = ["{model}"]

if locals() is not globals():
    # pythonfmu's own binary (the build without a C compiler) executes this code again at every
    # fmi2Instantiate with the imported module's namespace as globals, then releases that namespace once
    # more than it took it: one reference kept per execution balances that release
    globals().setdefault("_namespace_references", []).append(globals())
'''


def bundle_files() -> dict[str, bytes]:
    """The code every softarm FMU bundles, by path inside its bundle package (relative imports only).

    The bundle is not ``softarm`` and not any of its sub-packages' names, so that it never shadows the
    installed package (pythonfmu puts ``resources/`` first on ``sys.path``). Every FMU of one build
    bundles the same files, so that the FMUs of one process share one copy of them.
    """
    files: dict[str, bytes] = {}
    for name in BUNDLED_FMU_MODULES:
        files[f"fmus/{name}"] = (PACKAGE_ROOT / "fmus" / name).read_bytes()
    for package in BUNDLED_PACKAGES:
        for source in sorted((PACKAGE_ROOT / package).glob("*.py")):
            files[f"{package}/{source.name}"] = source.read_bytes()
    # Every module is imported with the package: a host may delete an FMU's unpacked resources/ once it
    # is loaded (fmpy does), and a later FMU of the same bundle then finds every module in sys.modules
    # instead of looking for it in a folder that is gone.
    modules = sorted(path.removesuffix(".py").replace("/", ".") for path in files)
    init = [
        '"""The code a softarm FMU runs, bundled by `softarm build`; every module is loaded at once."""',
        "",
        "from importlib import import_module",
        "",
        f"for _module in {tuple(m.removesuffix('.__init__') for m in modules)!r}:",
        '    import_module(f".{_module}", __name__)',
    ]
    files["__init__.py"] = ("\n".join(init) + "\n").encode()
    return files


def bundle_name(files: dict[str, bytes]) -> str:
    """The bundle's package name: ``softarm_fmu_`` and 12 hex digits of the sha256 of its files.

    Python caches a module by name for the whole process, and two FMUs loaded in one process (a run, a
    sweep worker, a libcosim host) see each other's bundled modules; a name derived from the content
    guarantees that one name always stands for the same code.
    """
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.encode() + b"\0" + hashlib.sha256(files[path]).digest())
    return BUNDLE_PREFIX + digest.hexdigest()[:12]


@contextmanager
def installed_pythonfmu() -> Iterator[None]:
    """``pythonfmu`` as installed, in ``sys.modules`` for the duration of a build.

    Every pythonfmu FMU carries a copy of pythonfmu's Python files in ``resources/pythonfmu``, and its
    binary puts ``resources/`` first on ``sys.path``: an FMU instantiated in this process before pythonfmu
    was imported leaves that copy in ``sys.modules``. Its builder then looks for the binaries it packs
    beside itself, in an unpacked FMU that holds none (and that its host may since have deleted). The
    copy's modules are set aside while the installed package builds, and put back afterwards for the
    instances that use them.

    Raises
    ------
    BuildError
        pythonfmu is not installed.
    """
    try:
        installed = Path(str(importlib.metadata.distribution("pythonfmu").locate_file("pythonfmu")))
    except importlib.metadata.PackageNotFoundError:
        raise BuildError("pythonfmu is not installed: `pip install pythonfmu` (softarm needs it)") from None
    current = sys.modules.get("pythonfmu")
    if current is None or Path(current.__file__ or "").resolve().parent == installed.resolve():
        yield
        return
    set_aside = {n: m for n, m in sys.modules.items() if n == "pythonfmu" or n.startswith("pythonfmu.")}
    for name in set_aside:
        del sys.modules[name]
    try:
        spec = importlib.util.spec_from_file_location(
            "pythonfmu", installed / "__init__.py", submodule_search_locations=[str(installed)]
        )
        if spec is None or spec.loader is None:
            raise BuildError(f"pythonfmu is not importable from {installed}")
        module = importlib.util.module_from_spec(spec)
        sys.modules["pythonfmu"] = module
        spec.loader.exec_module(module)
        yield
    finally:
        for name in [n for n in sys.modules if n == "pythonfmu" or n.startswith("pythonfmu.")]:
            del sys.modules[name]
        sys.modules.update(set_aside)


def build_fmu(spec: FmuSpec, dest_dir: Path) -> Path:
    """Build one FMU into ``dest_dir`` and repair its model description; return the FMU path.

    The FMU is built and repaired beside its place and then renamed into it: a run or sweep reading
    the previous FMU of that name meanwhile sees either the previous file or the finished new one.
    """
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".softarm_build_", dir=dest_dir) as beside:
        fmu = _build_repaired(spec, Path(beside))
        target = dest_dir / fmu.name
        os.replace(fmu, target)
    return target


def _build_repaired(spec: FmuSpec, dest_dir: Path) -> Path:
    with installed_pythonfmu():
        from pythonfmu import FmuBuilder

        files = bundle_files()
        bundle = bundle_name(files)
        wrapper = Path(spec.script).stem
        with tempfile.TemporaryDirectory(prefix="softarm_build_") as tmp:
            staging = Path(tmp)
            for path, data in files.items():
                target = staging / bundle / path
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
            # the module the FMU's binary executes (resources/slavemodule.txt): the class, nothing else
            script = staging / "script" / f"{bundle}_{wrapper}.py"
            script.parent.mkdir()
            script.write_text(ENTRY_MODULE.format(model=spec.class_name, bundle=bundle, wrapper=wrapper))
            # an FMU of this bundle running in this process keeps its modules; the build imports its own
            ours = [m for m in sys.modules if m == bundle or m.startswith(f"{bundle}.")]
            loaded = {m: sys.modules.pop(m) for m in ours}
            sys.path.insert(0, str(staging))  # pythonfmu imports the script, which imports the bundle
            try:
                fmu = FmuBuilder.build_FMU(
                    script,
                    dest=dest_dir,
                    project_files=[staging / bundle],
                    needsExecutionTool=False,
                    canGetAndSetFMUstate=True,
                    canSerializeFMUstate=True,
                    canHandleVariableCommunicationStepSize=True,
                )
            finally:
                sys.path.remove(str(staging))
                sys.path[:] = [p for p in sys.path if p != str(script.parent)]
                # the build's own imports of the bundle point into a folder that is gone now
                for name in [m for m in sys.modules if m == bundle or m.startswith(f"{bundle}.")]:
                    del sys.modules[name]
                sys.modules.update(loaded)
                sys.modules.pop(script.stem, None)
    module = importlib.import_module(f"softarm.fmus.{wrapper}")
    _repair_archive(Path(fmu), getattr(module, spec.class_name).output_dependencies, spec.class_name)
    return Path(fmu)


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 C headers that fmpy ships (``fmi2Functions.h``)."""
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise BuildError(f"fmpy's FMI 2.0 headers are missing in {folder}")
    return folder


def compile_python_host(model_identifier: str, guid: str, compiler: str) -> bytes:
    """Compile the Python-hosting binary (``fmus/c/python_host/``) for one FMU and return the shared library.

    Parameters
    ----------
    model_identifier : str
        The FMU's model identifier, also the name of its slave class.
    guid : str
        The modelDescription's GUID, checked by fmi2Instantiate.
    compiler : str
        Path of the C compiler.

    Raises
    ------
    BuildError
        The compiler failed (its output is in the message).
    """
    for name, value in (("model identifier", model_identifier), ("GUID", guid)):
        if not value or any(not (ch.isalnum() or ch in "-_{}") for ch in value):
            raise BuildError(f"{name} {value!r} cannot be compiled in (letters, digits, - _ {{ }} only)")
    with tempfile.TemporaryDirectory(prefix="softarm_cc_") as tmp:
        out = Path(tmp) / f"{model_identifier}.so"
        (Path(tmp) / CALL_STATES_HEADER).write_text(call_states_header(), encoding="ascii")
        argv = [
            compiler,
            "-shared",
            "-fPIC",
            "-O2",
            "-std=c11",
            "-Wall",
            "-Wno-format-truncation",  # messages are cut at their buffer size on purpose
            "-fvisibility=default",
            # calls inside the binary (its Python built-ins call its FMI functions) bind to its own
            # functions, never to another FMU's of the same name loaded with RTLD_GLOBAL
            "-Wl,-Bsymbolic",
            f"-I{tmp}",
            f"-I{COMMON_DIR}",
            f"-I{fmi_headers()}",
            f'-DSOFTARM_MODEL_IDENTIFIER="{model_identifier}"',
            f'-DSOFTARM_GUID="{guid}"',
            "-o",
            str(out),
            str(PYTHON_HOST_SOURCE),
            str(COMMON_SOURCE),
            "-ldl",
            "-lpthread",
        ]
        proc = subprocess.run(argv, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out.is_file():
            raise BuildError(f"compiling {PYTHON_HOST_SOURCE.name} failed ({' '.join(argv)}):\n{proc.stderr}")
        return out.read_bytes()


def python_record() -> bytes:
    """``resources/softarm_python.txt``: this interpreter, its libpython, prefix and site-packages.

    The Python-hosting binary reads it when it must start Python itself and ``SOFTARM_PYTHON`` is not set.
    An interpreter without a shared libpython gets an empty ``libpython`` line (the binary then says so).
    """
    from ..orchestrator.hostenv import HostEnvironmentError, libpython_path, python_path_entries

    try:
        libpython = str(libpython_path())
    except HostEnvironmentError:
        libpython = ""
    lines = [f"executable={sys.executable}", f"libpython={libpython}", f"prefix={sys.base_prefix}"]
    lines += [f"sitepackages={p}" for p in python_path_entries()[:8]]  # the binary reads up to 8
    lines.append("numpy=1")
    return ("\n".join(lines) + "\n").encode()


def fmu_spec(model_name: str) -> FmuSpec:
    """The :class:`FmuSpec` of ``SoftArmPlant`` or ``SoftArmController``."""
    for spec in FMUS:
        if spec.class_name == model_name:
            return spec
    raise BuildError(f"unknown FMU {model_name!r}; known: {[s.class_name for s in FMUS]}")


def is_checkout() -> bool:
    """Whether softarm runs from its source tree: the folder above the package holds softarm's
    ``pyproject.toml`` (an editable install, or the repository on ``sys.path``)."""
    import tomllib

    try:
        project = tomllib.loads((PACKAGE_ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return project.get("project", {}).get("name") == "softarm"


def default_fmu_dir() -> Path:
    """Where ``softarm build`` writes the FMUs and every command looks for them.

    In this order: the folder named by ``$SOFTARM_FMU_DIR``; ``build/fmus/`` of the source tree when
    softarm runs from a checkout (``build/`` holds every build output, apart from the sources); else the
    user's cache folder (``platformdirs.user_cache_path``, e.g.
    ``~/.cache/softarm/<version>/fmus`` on Linux), one per softarm version.
    """
    named = os.environ.get(FMU_DIR_VARIABLE)
    if named:
        return Path(named).expanduser().resolve()
    if is_checkout():
        return PACKAGE_ROOT / "build" / "fmus"
    import platformdirs

    from ..orchestrator.provenance import softarm_version

    return platformdirs.user_cache_path("softarm") / softarm_version() / "fmus"


def build_all(dest_dir: Path | None = None) -> list[Path]:
    """Build every softarm FMU into ``dest_dir`` (default: :func:`default_fmu_dir`)."""
    dest = default_fmu_dir() if dest_dir is None else dest_dir
    return [build_fmu(spec, dest) for spec in FMUS]


def repair_model_description(xml: bytes, output_dependencies: dict[str, tuple[str, ...]]) -> bytes:
    """Return the repaired modelDescription.xml: units, dependencies, InitialUnknowns, flags, experiment."""
    root = ET.fromstring(xml)
    cosim = root.find("CoSimulation")
    for flag, value in (
        ("needsExecutionTool", "false"),
        ("canGetAndSetFMUstate", "true"),
        ("canSerializeFMUstate", "true"),
        ("canHandleVariableCommunicationStepSize", "true"),
    ):
        cosim.set(flag, value)
    variables = root.find("ModelVariables").findall("ScalarVariable")
    index = {v.get("name"): i + 1 for i, v in enumerate(variables)}
    units = sorted({child.get("unit") for v in variables for child in v if child.get("unit")})
    unknown = [u for u in units if u not in BASE_UNITS]
    if unknown:
        raise BuildError(f"units {unknown} have no entry in fmus.build.BASE_UNITS")
    for v in variables:
        if v.get("causality") == "parameter" and v.get("variability") is None:
            raise BuildError(f"parameter {v.get('name')} has no variability")
    unit_defs = ET.Element("UnitDefinitions")
    for unit in units:
        ET.SubElement(
            ET.SubElement(unit_defs, "Unit", name=unit),
            "BaseUnit",
            {k: str(e) for k, e in BASE_UNITS[unit].items()},
        )
    for old in root.findall("UnitDefinitions") + root.findall("DefaultExperiment"):
        root.remove(old)
    root.append(unit_defs)
    root.append(ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v.get("name") for v in variables if v.get("causality") == "output"]
    out_node = ET.SubElement(structure, "Outputs")
    for name in outputs:
        deps = output_dependencies.get(name, ())
        missing = [d for d in deps if d not in index]
        if missing:
            raise BuildError(f"output {name} depends on unknown variables {missing}")
        attrib = {"index": str(index[name]), "dependencies": " ".join(str(index[d]) for d in deps)}
        if deps:
            attrib["dependenciesKind"] = " ".join("dependent" for _ in deps)
        ET.SubElement(out_node, "Unknown", attrib)
    initial = ET.SubElement(structure, "InitialUnknowns")
    for name in outputs:  # initial outputs are calculated from parameters and inputs: no attribute = all
        ET.SubElement(initial, "Unknown", index=str(index[name]))
    children = sorted(root, key=lambda e: ELEMENT_ORDER.index(e.tag))
    for child in list(root):
        root.remove(child)
    root.extend(children)
    for element in root.iter():
        element.tail = None
        if element.text is not None and not element.text.strip():
            element.text = None
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _repair_archive(
    fmu: Path, output_dependencies: dict[str, tuple[str, ...]], model_identifier: str | None = None
) -> None:
    """Rewrite ``fmu`` with a repaired modelDescription.xml and our Linux binary (see the module docstring);
    binaries of other platforms are left out.

    ``model_identifier`` ``None`` keeps pythonfmu's binary (repaired), as does a machine without a C
    compiler.
    """
    with zipfile.ZipFile(fmu) as archive:
        entries = [(info, archive.read(info)) for info in archive.infolist()]
    names = [info.filename for info, _ in entries]
    if not any(_is_linux_binary(n) for n in names):
        raise BuildError(f"{fmu.name} has no binaries/linux64/*.so (entries: {names})")
    host_binary = None
    if model_identifier is not None:
        compiler = c_compiler()
        if compiler is None:
            warnings.warn(
                f"{fmu.name}: no C compiler (cc, gcc or $CC) found: the FMU carries pythonfmu's binary, "
                'which runs in Python hosts (fmpy, libcosimpy, ecospy) but needs `eval "$(softarm env)"` '
                "in native FMI hosts; install gcc and run `softarm build` again",
                NoCompilerWarning,
                stacklevel=2,
            )
        else:
            xml = next(data for info, data in entries if info.filename == "modelDescription.xml")
            guid = ET.fromstring(xml).get("guid", "")
            host_binary = compile_python_host(model_identifier, guid, compiler)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
        for info, data in entries:
            if info.filename.startswith("binaries/") and not _is_linux_binary(info.filename):
                continue  # pythonfmu's other platforms (win64): binaries we neither build nor test
            if info.filename == "modelDescription.xml":
                data = repair_model_description(data, output_dependencies)
            elif _is_linux_binary(info.filename):
                if host_binary is not None:
                    data = host_binary
                else:
                    try:
                        data, _ = patch_unload_hook(data, f"{fmu.name}:{info.filename}")
                    except BinaryPatchError as exc:
                        raise BuildError(str(exc)) from exc
            archive.writestr(info, data)
        if host_binary is not None:
            archive.writestr(f"resources/{PYTHON_RECORD}", python_record())
    tmp.replace(fmu)


def _is_linux_binary(filename: str) -> bool:
    return filename.startswith("binaries/linux64/") and filename.endswith(".so")


def build_command(
    builder: Callable[..., list[Path]],
    prog: str,
    description: str,
    argv: list[str] | None,
    platforms: tuple[str, ...] | None = None,
) -> int:
    """A build's command line (``--out DIR``): ``builder(out)``, then each FMU built, one line each.

    With ``platforms`` (the names a build can target) it also takes ``--platform NAME`` (repeatable;
    default: every platform) and calls ``builder(out, platforms=names or None)``.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(
        "--out", type=Path, default=None, help=f"destination folder (default: {default_fmu_dir()})"
    )
    if platforms is not None:
        parser.add_argument(
            "--platform",
            action="append",
            choices=platforms,
            default=None,
            help=f"build for this platform only (repeatable; default: {', '.join(platforms)})",
        )
    args = parser.parse_args(argv)
    if platforms is None:
        built = builder(args.out)
    else:
        built = builder(args.out, platforms=None if args.platform is None else tuple(args.platform))
    for fmu in built:
        print(f"built {fmu}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command line: build the FMUs (``python -m softarm.fmus.build [--out DIR]``)."""
    return build_command(build_all, "softarm build", "Build the softarm FMUs.", argv)


if __name__ == "__main__":
    raise SystemExit(main())
