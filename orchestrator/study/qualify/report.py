"""The report folder: ``report.html`` (self-contained), ``report.json``, ``junit.xml`` and the PNG figures.

A qualification writes its report as a run writes its results (:class:`orchestrator.outdir.OutputTransaction`
over :data:`REPORT_FOLDER`): into a staging folder beside the report folder, which replaces the report
folder whole once every file is written; a qualification that does not finish leaves the previous report
as it was.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from ...outdir import METADATA_NAME, FolderKind, OutputFolderError, read_json
from .checks import LEVELS, Check, QualifyError

__all__ = ["REPORT_FILES", "REPORT_FOLDER", "ReportFolderError", "write_report"]

#: what a report folder holds (metadata.json: the staging's record, then the list of files written)
REPORT_FILES = ("report.html", "report.json", "junit.xml", "*.png", METADATA_NAME)
_REPORT_KEYS = frozenset({"identity", "passed", "counts", "checks"})


class ReportFolderError(QualifyError, OutputFolderError):
    """The report folder cannot be used (it holds files no qualification wrote, it is not a folder ...)."""


def _is_report(path: Path) -> bool:
    """``path`` (a report.json) is one a qualification wrote: its keys."""
    data = read_json(path)
    return isinstance(data, dict) and _REPORT_KEYS <= set(data)


#: a qualification's report folder, known by its report.json (:func:`orchestrator.outdir.check_folder`)
REPORT_FOLDER = FolderKind(
    "qualification",
    "report.json",
    _is_report,
    REPORT_FILES,
    example="qualify-report",
    option="--report",
    error=ReportFolderError,
)

_COLOURS = {"PASS": "#1a7f37", "FAIL": "#cf222e", "N/A": "#6e7781"}


def write_report(folder: Path, checks: Sequence[Check], identity: Mapping[str, Any]) -> dict[str, Path]:
    """Write the three report files into ``folder`` (figures are already there); return their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    counts = {v: sum(c.verdict == v for c in checks) for v in ("PASS", "FAIL", "N/A")}
    data = {
        "identity": dict(identity),
        "passed": counts["FAIL"] == 0,
        "counts": counts,
        "checks": [c.to_data() for c in checks],
    }
    paths = {"json": folder / "report.json", "junit": folder / "junit.xml", "html": folder / "report.html"}
    paths["json"].write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    paths["junit"].write_bytes(_junit(checks, identity))
    paths["html"].write_text(_html(folder, checks, identity, counts), encoding="utf-8")
    return paths


def _junit(checks: Sequence[Check], identity: Mapping[str, Any]) -> bytes:
    suites = ET.Element("testsuites", name=f"softarm qualify {identity.get('fmu', '')}")
    for level in LEVELS:
        mine = [c for c in checks if c.level == level]
        if not mine:
            continue
        suite = ET.SubElement(
            suites,
            "testsuite",
            name=level,
            tests=str(len(mine)),
            failures=str(sum(c.failed for c in mine)),
            skipped=str(sum(c.verdict == "N/A" for c in mine)),
        )
        for c in mine:
            case = ET.SubElement(suite, "testcase", classname=f"qualify.{level}", name=c.id)
            if c.failed:
                failure = ET.SubElement(case, "failure", message=c.why[:500])
                failure.text = f"measured {c.value}; threshold {c.threshold}\n" + "\n".join(c.log)
            elif c.verdict == "N/A":
                ET.SubElement(case, "skipped", message=c.why[:500])
    return ET.tostring(suites, encoding="utf-8", xml_declaration=True)


def _html(
    folder: Path, checks: Sequence[Check], identity: Mapping[str, Any], counts: Mapping[str, int]
) -> str:
    e = html.escape
    verdict = "PASS" if counts["FAIL"] == 0 else "FAIL"
    rows = "\n".join(
        f'<tr id="{e(c.id)}"><td><code>{e(c.id)}</code></td><td>{e(c.level)}</td>'
        f'<td class="v" style="color:{_COLOURS[c.verdict]}">{e(c.verdict)}</td><td>{e(c.value)}</td>'
        f"<td>{e(c.threshold)}</td><td>{e(c.why)}</td></tr>"
        for c in checks
    )
    figures = []
    for name in dict.fromkeys(f for c in checks for f in c.figures):
        png = folder / name
        if png.is_file():
            b64 = base64.b64encode(png.read_bytes()).decode("ascii")
            figures.append(
                f'<figure><img alt="{e(name)}" src="data:image/png;base64,{b64}">'
                f"<figcaption>{e(name)}</figcaption></figure>"
            )
    ident = "".join(f"<tr><th>{e(str(k))}</th><td>{e(str(v))}</td></tr>" for k, v in identity.items())
    bad = [c for c in checks if c.failed]
    failed = (
        '<p id="failed">Failed: '
        + ", ".join(f'<a href="#{e(c.id)}"><code>{e(c.id)}</code></a>' for c in bad)
        + "</p>"
        if bad
        else ""
    )
    logs = "\n".join(f"{c.id}: {line}" for c in checks for line in c.log)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>softarm qualify: {e(str(identity.get("fmu", "")))}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; }} table {{ border-collapse: collapse; }}
td, th {{ border: 1px solid #d0d7de; padding: 2px 6px; font-size: 13px; text-align: left;
  vertical-align: top; }}
.v {{ font-weight: bold; }} img {{ max-width: 100%; }} pre {{ background: #f6f8fa; padding: 0.5em; }}
</style></head><body>
<h1>softarm qualify: <span id="verdict" style="color:{_COLOURS[verdict]}">{verdict}</span></h1>
<p>{counts["PASS"]} passed, {counts["FAIL"]} failed, {counts["N/A"]} not applicable.</p>
{failed}
<h2>Component</h2><table id="identity">{ident}</table>
<h2>Checks</h2>
<table id="checks">
<tr><th>id</th><th>level</th><th>verdict</th><th>measured</th><th>threshold</th><th>why</th></tr>
{rows}
</table>
<h2>Figures</h2>
{"".join(figures) or "<p>No figures (the levels that draw them did not run).</p>"}
<h2>Log</h2>
<pre id="log">{e(logs) or "no messages"}</pre>
</body></html>
"""
