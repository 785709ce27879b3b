"""Every broken input of docs/guide/scenarios.md (checks before a run) through the real CLI, before anything
is touched.

Each case runs ``softarm run`` in a subprocess with ``--out`` on a copy of a finished earlier run and
asserts: exit status 1, exactly the expected lines on stderr (one per problem, each naming the file or
value), nothing on stdout, no "Traceback", and the earlier run's folder byte-identical afterwards. The
subprocess gets a private TMPDIR, so an SSP's unpacked FMUs that are left behind would show.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from softarm.orchestrator.study.runs import SCENARIO_DIR

REPO = Path(__file__).resolve().parents[2]
TIMEOUT = 600  # s: generous, for a loaded machine; no case should come near it


@dataclass(frozen=True)
class Env:
    """What a case builds its command from."""

    tmp: Path
    plant: Path
    controller: Path

    @property
    def swap(self) -> list[str]:
        return ["--plant", str(self.plant), "--controller", str(self.controller)]

    def toml(self, name: str = "s.toml", edit: Callable[[str], str] = lambda s: s) -> Path:
        """The default scenario with this session's FMUs, changed by ``edit``."""
        text = (SCENARIO_DIR / "default.toml").read_text(encoding="utf-8")
        text = text.replace("{fmus}/SoftArmPlant.fmu", str(self.plant))
        text = text.replace("{fmus}/SoftArmController.fmu", str(self.controller))
        path = self.tmp / name
        path.write_text(edit(text), encoding="utf-8")
        return path


def softarm(*args: str, cwd: Path, tmpdir: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "TMPDIR": str(tmpdir)}
    env.pop("SOFTARM_TRACEBACK", None)
    return subprocess.run(
        [sys.executable, "-m", "softarm", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        check=False,
    )


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` with its bytes (folders as empty entries)."""
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
        for p in sorted(folder.rglob("*"))
    }


def rewrite_zip(src: Path, dst: Path, change: Callable[[str, bytes], bytes | None]) -> Path:
    """A copy of the zip ``src`` whose members pass through ``change`` (None drops the member)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = change(info.filename, zin.read(info))
            if data is not None:
                zout.writestr(info, data)
    return dst


def md_change(fn: Callable[[bytes], bytes]) -> Callable[[str, bytes], bytes | None]:
    return lambda name, data: fn(data) if name == "modelDescription.xml" else data


def tau1_integer(xml: bytes) -> bytes:
    """tau1 declared Integer (discrete, so that fmpy's validation passes and the contract check speaks)."""
    out, n = re.subn(
        rb'(<ScalarVariable name="tau1"[^>]*)variability="continuous">(\s*)<Real[^/]*/>',
        rb'\1variability="discrete">\2<Integer />',
        xml,
    )
    assert n == 1, "the plant's modelDescription changed: adapt this fixture"
    return out


def _no_value_reference(xml: bytes) -> bytes:
    out, n = re.subn(rb'(<ScalarVariable name="tau1") valueReference="\d+"', rb"\1", xml)
    assert n == 1, "the plant's modelDescription changed: adapt this fixture"
    return out


def _q1_in_metres(xml: bytes) -> bytes:
    out, n = re.subn(rb'(<ScalarVariable name="q1"[^>]*>\s*<Real[^>]*?)unit="rad"', rb'\1unit="m"', xml)
    assert n == 1, "the plant's modelDescription changed: adapt this fixture"
    return out


# ------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def previous(tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path, controller_fmu: Path) -> Path:
    """A finished earlier run (10 ms, runs A and B) that no refused run may change."""
    out = tmp_path_factory.mktemp("previous") / "results"
    tmp = tmp_path_factory.mktemp("tmpdir")
    done = softarm(
        "run", "--set", "experiment.stop=0.01", "--no-figures", "--out", str(out),
        "--plant", str(plant_fmu), "--controller", str(controller_fmu),
        cwd=out.parent, tmpdir=tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "metadata.json").is_file() and (out / "constant-stiffness" / "metadata.json").is_file()
    return out


@pytest.fixture
def env(tmp_path: Path, plant_fmu: Path, controller_fmu: Path) -> Env:
    return Env(tmp_path, plant_fmu, controller_fmu)


@pytest.fixture(scope="module")
def ssp(tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path, controller_fmu: Path) -> Path:
    """The default scenario (10 ms) exported as an SSP with this session's FMUs."""
    folder = tmp_path_factory.mktemp("ssp")
    env = Env(folder, plant_fmu, controller_fmu)
    path = folder / "a.ssp"
    done = softarm(
        "export-ssp", str(env.toml()), str(path), "--set", "experiment.stop=0.01", cwd=folder, tmpdir=folder
    )
    assert done.returncode == 0, done.stderr
    return path


def ssd_change(old: bytes, new: bytes) -> Callable[[str, bytes], bytes | None]:
    def change(name: str, data: bytes) -> bytes:
        if name != "SystemStructure.ssd":
            return data
        assert old in data, f"{old!r} not in the exported SSD: adapt this test"
        return data.replace(old, new)

    return change


# ------------------------------------------------------------------------------- the cases
def _loop(env: Env, name: str) -> Path:
    (env.tmp / f"{name}.a").symlink_to(env.tmp / f"{name}.b")
    (env.tmp / f"{name}.b").symlink_to(env.tmp / f"{name}.a")
    return env.tmp / f"{name}.a"


def _looped_toml(env: Env) -> Path:
    (env.tmp / "loop.toml").symlink_to(env.tmp / "other.toml")
    (env.tmp / "other.toml").symlink_to(env.tmp / "loop.toml")
    return env.tmp / "loop.toml"


def _truncated_so(env: Env) -> Path:
    return rewrite_zip(
        env.plant, env.tmp / "so.fmu", lambda n, d: d[: len(d) // 3] if n.endswith(".so") else d
    )


def _ssp_variant(env: Env, ssp: Path, change: Callable[[str, bytes], bytes | None]) -> Path:
    return rewrite_zip(ssp, env.tmp / "b.ssp", change)


def _plant(path: Path, e: Env) -> list[str]:
    return ["--plant", str(path), "--controller", str(e.controller)]


def _typos(t: str) -> str:
    t = t.replace('"plant.q1 -> controller.q1"', '"plant.q1 -> controler.q1"')
    return t.replace('"plant.q2dot -> controller.q2dot"', '"plant.q2dott -> controller.q2dot"')


def _no_stop(t: str) -> str:
    return re.sub(r"(?m)^stop = .*\n", "", t)


def _drop(name: Callable[[str], bool]) -> Callable[[str, bytes], bytes | None]:
    return lambda n, d: None if name(n) else d


def _ssp_source(e: Env, s: Path, source: bytes) -> list[str]:
    change = ssd_change(b'source="resources/SoftArmPlant.fmu"', b'source="' + source + b'"')
    return [str(_ssp_variant(e, s, change))]


UP = b"../" * 12
SET = "--set"
#: (id, command builder, the expected stderr lines as regular expressions, one per line)
CASES: list[tuple[str, Callable[[Env, Path], list[str]], list[str]]] = [
    ("parameter typo", lambda e, s: [*e.swap, SET, "plant.mass1=2"],
     [r"plant\.mass1: instance 'plant' has no variable 'mass1' \(did you mean"]),
    ("string for a Real parameter", lambda e, s: [*e.swap, SET, "plant.m1=abc"],
     [r"plant\.m1 = 'abc': a Real parameter takes a number"]),
    ("string for experiment.stop", lambda e, s: [*e.swap, SET, "experiment.stop=abc"],
     [r"experiment\.stop must be a number, got 'abc'"]),
    ("negative step and stop before start",
     lambda e, s: [*e.swap, SET, "experiment.step=-1", SET, "experiment.stop=-5"],
     [r"experiment\.step must be > 0, got -1",
      r"experiment\.stop must be > experiment\.start \(0\), got -5"]),
    ("a bad experiment and a parameter typo: both",
     lambda e, s: [*e.swap, SET, "experiment.step=-1", SET, "plant.mass1=2"],
     [r"experiment\.step must be > 0, got -1",
      r"plant\.mass1: instance 'plant' has no variable 'mass1'"]),
    ("a bad experiment and a missing FMU: both",
     lambda e, s: [*_plant(e.tmp / "nope.fmu", e), SET, "experiment.step=-1"],
     [r"experiment\.step must be > 0, got -1", r"--plant /\S+/nope\.fmu: no such file"]),
    ("step against the controller's T", lambda e, s: [*e.swap, SET, "experiment.step=2e-3"],
     [r"experiment\.step = 0\.002 s differs from the controller's sample period controller\.T = 0\.001 s"]),
    ("stop = 1e300", lambda e, s: [*e.swap, SET, "experiment.stop=1e300"],
     [r"experiment: 1e\+303 communication steps .* more than the limit of 1e\+09"]),
    ("stop = 1e5", lambda e, s: [*e.swap, SET, "experiment.stop=1e5"],
     [r"experiment: 100000001 recorded rows .* GiB of memory, more than the limit of 2 GiB; "
      r"set experiment\.record_every >= \d+"]),
    ("non-finite parameters", lambda e, s: [*e.swap, SET, "plant.m1=inf", SET, "controller.Lambda1=nan"],
     [r"plant\.m1 = inf: a parameter value must be finite",
      r"controller\.Lambda1 = nan: a parameter value must be finite"]),
    # out of a range: said once (not again for run B), in the FMU's words where it has no declared range
    ("a value below its declared min", lambda e, s: [*e.swap, SET, "plant.m1=-1"],
     [r"plant\.m1 = -1 kg is out of range: it must be > 0 kg$"]),
    ("a value above its declared max", lambda e, s: [*e.swap, SET, "plant.h_max=5"],
     [r"plant\.h_max = 5 s is out of range: it must be in \[1e-07, 1\] s$"]),
    ("an Integer out of its declared range", lambda e, s: [*e.swap, SET, "controller.Sd1_switches=7"],
     [r"controller\.Sd1_switches = 7 is out of range: it must be in \[0, 4\]$"]),
    ("an option value the controller does not have",
     lambda e, s: [*e.swap, SET, "controller.reference_source=inputs"],
     [r"controller\.reference_source = 'inputs' is not allowed: it must be one of 'internal', 'input'$"]),
    ("lmin above lmax", lambda e, s: [*e.swap, SET, "controller.lmin1=0.4"],
     [r"controller\.lmax1 = 0\.3 m is not allowed: it must be > lmin1 = 0\.4$"]),
    ("an initial angle outside its joint's range", lambda e, s: [*e.swap, SET, "plant.q1_0=3"],
     [r"plant: initial state q1_0 = 3\.0 rad is not allowed: it must lie in the joint's range "
      r"\[0, 1\.875\]"]),
    ("an override without its instance", lambda e, s: [*e.swap, SET, "m1=2", SET, "P_max=5e5"],
     [r"override 'm1=2' names no instance: did you mean 'plant\.m1=2'\?$",
      r"override 'P_max=5e5' names no instance: did you mean 'plant\.P_max=5e5' or "
      r"'controller\.P_max=5e5'\?$"]),
    ("an override given twice", lambda e, s: [*e.swap, SET, "plant.m1=2", SET, "plant.m1=3"],
     [r"override 'plant\.m1' is given twice \(plant\.m1=2, plant\.m1=3\): give it once$"]),
    ("a FIFO as the plant", lambda e, s: _plant(_fifo(e.tmp / "pipe.fmu"), e),
     [r"--plant /\S+/pipe\.fmu: is not a regular file"]),
    ("a device as the scenario", lambda e, s: [str(_device_toml(e))],
     [r"scenario /\S+/zero\.toml: is not a regular file"]),
    ("a scenario file beyond the size limit", lambda e, s: [str(_big_toml(e))],
     [r"scenario /\S+/big\.toml: has 16777217 bytes, more than the limit of 16777216"]),
    ("a zip bomb as the plant", lambda e, s: _plant(_bomb(e.tmp / "bomb.fmu"), e),
     [r"--plant /\S+/bomb\.fmu: member 'binaries/linux64/x\.so' unpacks to 536870913 bytes, more than "
      r"the limit of 536870912"]),
    ("malformed override", lambda e, s: [*e.swap, SET, "plant.m1"],
     [r"override 'plant\.m1' must look like 'instance\.name=value'"]),
    ("unknown instance in an override", lambda e, s: [*e.swap, SET, "plnt.m1=1"],
     [r"override 'plnt\.m1=1': unknown instance 'plnt' \(did you mean 'plant'\?\)"]),
    ("two typos in the connections", lambda e, s: [str(e.toml(edit=_typos))],
     [r"connection plant\.q1 -> controler\.q1: unknown instance 'controler' \(did you mean 'controller'\?\)",
      r"connection plant\.q2dott -> controller\.q2dot: instance 'plant' has no variable 'q2dott'"]),
    ("a key the file lacks", lambda e, s: [str(e.toml(edit=_no_stop))],
     [r"experiment\.stop is required"]),
    ("missing FMU via --plant", lambda e, s: _plant(e.tmp / "nope.fmu", e),
     [r"--plant /\S+/nope\.fmu: no such file"]),
    ("a controller given as the plant", lambda e, s: _plant(e.controller, e),
     [r"--plant /\S+/SoftArmController\.fmu is a controller FMU \(it meets the controller "
      r"contract\), not a plant"]),
    ("a contract variable of the wrong type",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "int.fmu", md_change(tau1_integer)), e),
     [r"--plant /\S+/int\.fmu does not meet the plant contract: tau1: type Integer, "
      r"expected Real"]),
    ("not a zip via --plant", lambda e, s: _plant(_write(e.tmp / "g.fmu", b"garbage"), e),
     [r"--plant /\S+/g\.fmu: not an FMU: not a zip archive"]),
    ("truncated zip via --plant",
     lambda e, s: _plant(_write(e.tmp / "t.fmu", e.plant.read_bytes()[:10_000]), e),
     [r"--plant /\S+/t\.fmu: not an FMU: not a zip archive"]),
    ("corrupt member via --plant", lambda e, s: _plant(_flip_member_byte(e.plant, e.tmp / "crc.fmu"), e),
     [r"--plant /\S+/crc\.fmu: not an FMU: .*corrupt"]),
    ("no modelDescription.xml via --plant",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "nomd.fmu", _drop(lambda n: n.startswith("model"))), e),
     [r"--plant /\S+/nomd\.fmu: not an FMU: the zip archive has no modelDescription\.xml"]),
    ("broken XML via --plant",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "xml.fmu", md_change(lambda d: d[: len(d) // 2])), e),
     [r"--plant /\S+/xml\.fmu: modelDescription\.xml cannot be read: "]),
    ("no binary for this platform",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "noso.fmu", _drop(lambda n: "linux64" in n)), e),
     [r"--plant /\S+/noso\.fmu: has no binary for this platform \(binaries/linux64/SoftArmPlant\.so\)"]),
    ("truncated binary (a bus error in-process)", lambda e, s: _plant(_truncated_so(e), e),
     [r"--plant /\S+/so\.fmu: its binary binaries/linux64/SoftArmPlant\.so cannot be loaded: "]),
    ("a variable without valueReference (a TypeError in fmpy)",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "novr.fmu", md_change(_no_value_reference)), e),
     [r"--plant /\S+/novr\.fmu: modelDescription\.xml cannot be read: int\(\) argument must be"]),
    ("a contract variable in the wrong unit",
     lambda e, s: _plant(rewrite_zip(e.plant, e.tmp / "unit.fmu", md_change(_q1_in_metres)), e),
     [r"--plant /\S+/unit\.fmu does not meet the plant contract: q1: unit 'm' has base "
      r"units m1, expected 'rad'"]),
    ("a folder as the plant", lambda e, s: _plant(e.tmp, e),
     [r"--plant /\S+: is a folder, not a file"]),
    ("not a zip via the TOML",
     lambda e, s: [str(e.toml(edit=lambda t: t.replace(str(e.plant), str(_write(e.tmp / "g.fmu", b"x")))))],
     [r"components\.plant\.fmu /\S+/g\.fmu: not an FMU: not a zip archive"]),
    ("symlink loop via --plant", lambda e, s: _plant(_loop(e, "fmu"), e),
     [r"--plant /\S+/fmu\.a: Too many levels of symbolic links"]),
    ("symlink loop as the scenario", lambda e, s: [str(_looped_toml(e))],
     [r"scenario /\S+/loop\.toml: Too many levels of symbolic links"]),
    ("TOML not UTF-8", lambda e, s: [str(_write(e.tmp / "latin.toml", b"# caf\xe9\n"))],
     [r"/\S+/latin\.toml: not UTF-8 text \(byte 0xe9 at offset 5\)"]),
    ("invalid TOML", lambda e, s: [str(_write(e.tmp / "bad.toml", b"[experiment\n"))],
     [r"/\S+/bad\.toml: invalid TOML: "]),
    ("unknown scenario", lambda e, s: ["no-such-scenario"],
     [r"no scenario 'no-such-scenario': give one of constant-stiffness, default, disturbance"]),
    ("SSP stopTime='abc'",
     lambda e, s: [str(_ssp_variant(e, s, ssd_change(b'stopTime="0.01"', b'stopTime="abc"')))],
     [r"/\S+/b\.ssp: stopTime: 'abc' is not a number"]),
    ("corrupt FMU inside an SSP",
     lambda e, s: [str(_ssp_variant(e, s, lambda n, d: d[:1000] if n.endswith("SoftArmPlant.fmu") else d))],
     [r"/\S+/b\.ssp: component 'plant' resources/SoftArmPlant\.fmu: not an FMU: not a zip archive"]),
    ("SSP source leading out of the archive", lambda e, s: _ssp_source(e, s, UP + bytes(e.plant)),
     [r"component 'plant': source '\.\./\.\./.*SoftArmPlant\.fmu' is outside the archive .*"
      r"--ssp-allow-outside"]),
    ("SSP source with an absolute path", lambda e, s: _ssp_source(e, s, bytes(e.plant)),
     [r"component 'plant': source '/\S+/SoftArmPlant\.fmu' is outside the archive"]),
    ("not an SSP", lambda e, s: [str(_write(e.tmp / "x.ssp", b"not a zip"))],
     [r"/\S+/x\.ssp: not an SSP archive \(zip\)"]),
]  # fmt: skip


def _fifo(path: Path) -> Path:
    os.mkfifo(path)  # opening it for reading would block until a writer comes: never
    return path


def _device_toml(e: Env) -> Path:
    (e.tmp / "zero.toml").symlink_to("/dev/zero")  # an endless file
    return e.tmp / "zero.toml"


def _big_toml(e: Env) -> Path:
    path = e.tmp / "big.toml"
    with path.open("wb") as f:
        f.truncate((16 << 20) + 1)  # sparse: no disk used
    return path


def _bomb(path: Path) -> Path:
    """A zip whose one member claims 512 MiB + 1 byte (written from a stream of zeros, compressed)."""
    with (
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf,
        zf.open("binaries/linux64/x.so", "w") as f,
    ):
        block = bytes(1 << 20)
        for _ in range(512):
            f.write(block)
        f.write(b"\0")
    return path


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _flip_member_byte(src: Path, dst: Path) -> Path:
    """A copy whose modelDescription.xml is stored uncompressed with one byte changed (CRC fails)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            data = zin.read(info)  # read as stored in the source, before the copy's method is set
            info.compress_type = zipfile.ZIP_STORED
            zout.writestr(info, data)
    raw = bytearray(dst.read_bytes())
    at = raw.index(b"<fmiModelDescription")
    raw[at + 1] ^= 0x01
    dst.write_bytes(bytes(raw))
    return dst


@pytest.mark.parametrize(("build", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_broken_input_is_one_line_per_problem_and_touches_nothing(
    build: Callable[[Env, Path], list[str]], expected: list[str], env: Env, ssp: Path, previous: Path
) -> None:
    out = env.tmp / "results"
    shutil.copytree(previous, out, symlinks=True)
    before = snapshot(out)
    tmpdir = env.tmp / "tmpdir"
    tmpdir.mkdir()
    args = build(env, ssp)
    beside = sorted(env.tmp.iterdir())
    done = softarm("run", *args, "--no-figures", "--out", str(out), cwd=env.tmp, tmpdir=tmpdir)
    lines = done.stderr.splitlines()
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert len(lines) == len(expected), done.stderr
    for line, pattern in zip(lines, expected, strict=True):
        assert line.startswith("softarm run: ") and re.search(pattern, line), (pattern, line)
    assert snapshot(out) == before, "the earlier run's folder changed"
    assert sorted(env.tmp.iterdir()) == beside, "a file or folder was made beside it (a lock, a partial run)"
    assert list(tmpdir.iterdir()) == [], "temporary files were left behind"


def test_a_missing_shipped_fmu_name_is_reported_before_any_build(env: Env, previous: Path) -> None:
    """``{fmus}/SoftArmPlnt.fmu``: "no such file" at once, and ``fmus/`` untouched (no rebuild)."""
    from softarm.orchestrator.study.runs import default_fmu_dir

    text = (SCENARIO_DIR / "default.toml").read_text(encoding="utf-8")
    assert "{fmus}/SoftArmPlant.fmu" in text
    typo = text.replace("{fmus}/SoftArmPlant.fmu", "{fmus}/SoftArmPlnt.fmu")
    toml = _write(env.tmp / "plnt.toml", typo.encode())
    fmus = default_fmu_dir()
    listing = {p.name: p.stat().st_mtime_ns for p in fmus.glob("*.fmu")}
    out = env.tmp / "results"
    shutil.copytree(previous, out)
    before = snapshot(out)
    done = softarm("run", str(toml), "--no-figures", "--out", str(out), cwd=env.tmp, tmpdir=env.tmp)
    assert done.returncode == 1
    expected = f"softarm run: components.plant.fmu {fmus / 'SoftArmPlnt.fmu'}: no such file"
    assert done.stderr.splitlines() == [expected]
    assert {p.name: p.stat().st_mtime_ns for p in fmus.glob("*.fmu")} == listing, "fmus/ was rebuilt"
    assert snapshot(out) == before


def test_a_key_given_by_set_need_not_be_in_the_file(env: Env) -> None:
    toml = env.toml(edit=lambda t: re.sub(r"(?m)^stop = .*\n", "", t))
    assert "stop =" not in toml.read_text()
    out = env.tmp / "results"
    done = softarm(
        "run", str(toml), "--set", "experiment.stop=0.005", "--no-companion", "--no-figures",
        "--out", str(out),
        cwd=env.tmp, tmpdir=env.tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "metadata.json").is_file()
    assert '"stop": 0.005' in (out / "metadata.json").read_text()


def test_an_ssp_run_removes_its_unpacked_fmus(env: Env, ssp: Path) -> None:
    tmpdir = env.tmp / "tmpdir"
    tmpdir.mkdir()
    done = softarm("run", str(ssp), "--no-figures", "--out", str(env.tmp / "r"), cwd=env.tmp, tmpdir=tmpdir)
    assert done.returncode == 0, done.stderr
    assert list(tmpdir.iterdir()) == [], "the unpacked FMUs were left behind"


def test_ssp_extract_dir_keeps_the_fmus_where_metadata_points(env: Env, ssp: Path) -> None:
    import json

    kept, out = env.tmp / "kept", env.tmp / "r"
    done = softarm(
        "run", str(ssp), "--ssp-extract-dir", str(kept), "--no-figures", "--out", str(out),
        cwd=env.tmp, tmpdir=env.tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    fmus = json.loads((out / "metadata.json").read_text())["fmus"]
    assert {Path(f["path"]).parent for f in fmus.values()} == {kept / "resources"}
    assert all(Path(f["path"]).is_file() for f in fmus.values())


def test_ssp_allow_outside_accepts_a_source_outside_the_archive(env: Env, ssp: Path) -> None:
    change = ssd_change(b'source="resources/SoftArmPlant.fmu"', b'source="' + bytes(env.plant) + b'"')
    outside = _ssp_variant(env, ssp, change)
    args = [str(outside), "--no-figures", "--out", str(env.tmp / "r")]
    assert softarm("run", *args, cwd=env.tmp, tmpdir=env.tmp).returncode == 1
    done = softarm("run", *args, "--ssp-allow-outside", cwd=env.tmp, tmpdir=env.tmp)
    assert done.returncode == 0, done.stderr


def test_ssp_member_and_archive_limits(tmp_path: Path, ssp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The limits are checked from the zip directory, before a byte is unpacked."""
    from softarm.orchestrator import ssp as ssp_module

    monkeypatch.setattr(ssp_module, "MAX_MEMBER_BYTES", 100_000)
    with pytest.raises(
        ssp_module.SSPError,
        match=r"member 'resources/\w+\.fmu' unpacks to \d+ bytes, more "
        r"than the limit of 100000 per member",
    ):
        ssp_module.load_ssp(ssp, extract_dir=tmp_path / "x")
    assert not (tmp_path / "x").exists()
    monkeypatch.setattr(ssp_module, "MAX_MEMBER_BYTES", 1 << 30)
    # below the two FMUs together (about 0.55 MB: Linux binaries only), above each of them (< 0.3 MB)
    monkeypatch.setattr(ssp_module, "MAX_EXTRACTED_BYTES", 400_000)
    with pytest.raises(
        ssp_module.SSPError, match=r"members unpack to \d+ bytes, more than the limit of 400000"
    ):
        ssp_module.load_ssp(ssp, extract_dir=tmp_path / "y")
    monkeypatch.setattr(ssp_module, "MAX_ARCHIVE_BYTES", 1000)
    with pytest.raises(ssp_module.SSPError, match=r"the archive has \d+ bytes, more than the limit of 1000"):
        ssp_module.load_ssp(ssp, extract_dir=tmp_path / "z")


def test_an_internal_error_is_one_line(env: Env) -> None:
    """A defect of softarm itself (here a TypeError raised inside the checks) is one line, no traceback."""
    script = (
        "import sys, softarm.orchestrator.study.app.cli as cli, softarm.orchestrator.preflight as p\n"
        "def boom(*a, **k):\n    raise TypeError('unsupported operand')\n"
        "p.prepare_system = boom\n"
        "sys.exit(cli.main(['run', '--out', sys.argv[1]]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(env.tmp / "r")], capture_output=True, text=True, timeout=TIMEOUT,
        env={k: v for k, v in os.environ.items() if k != "SOFTARM_TRACEBACK"}, check=False,
    )  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.splitlines() == [
        "softarm run: internal error (TypeError: unsupported operand); SOFTARM_TRACEBACK=1 shows where"
    ]
    assert not (env.tmp / "r").exists()


def test_an_fmi1_fmu_is_named_as_such_not_by_python_internals(tmp_path: Path) -> None:
    """An FMI 1.0 description fmpy cannot read (no numberOfEventIndicators): its version is the answer."""
    import zipfile

    from softarm.orchestrator.preflight import check_fmu_file

    fmu = tmp_path / "old.fmu"
    with zipfile.ZipFile(fmu, "w") as archive:
        archive.writestr(
            "modelDescription.xml",
            '<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" modelName="x" modelIdentifier="x" '
            'guid="{1}"><ModelVariables/><Implementation><CoSimulation_StandAlone/></Implementation>'
            "</fmiModelDescription>",
        )
    problems, binary = check_fmu_file(fmu)
    assert problems == [
        "is an FMI 1.0 FMU (co-simulation); this master runs FMI 2.0 and FMI 3.0 co-simulation and "
        "model-exchange FMUs"
    ]
    assert binary is None
