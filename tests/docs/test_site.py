"""The documentation site as a reader gets it: built by ``mkdocs build --strict``, it fetches nothing from
another server (fonts are the reader's own, MathJax is served by the site), and every formula of every
page is typeset by MathJax in headless Chromium with every address but the loopback unreachable.

Needs the docs extra (``pip install -e ".[docs]"``) and Chromium; CI installs both, elsewhere the tests
skip without them (:func:`tests.conftest.missing_prerequisite`).
"""

from __future__ import annotations

import functools
import html
import http.server
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: what a page may load from outside the site: nothing (links to other sites are not loads)
OUTSIDE = re.compile(r"<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)=\"(?:https?:)?//", re.IGNORECASE)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> Path:
    """The site, built once for this module into a temporary folder."""
    import importlib.util

    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("pymdownx") is None:
        prerequisite("mkdocs and its theme (the docs extra)", 'pip install -e ".[docs]"')
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    if "django-static-mathjax, which is not installed" in proc.stderr:
        prerequisite("django-static-mathjax (the docs extra)", 'pip install -e ".[docs]"')
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_the_site_serves_mathjax_itself_and_loads_nothing_from_outside(site: Path) -> None:
    assert (site / "assets" / "mathjax" / "tex-chtml.js").stat().st_size > 100_000
    assert "Apache License" in (site / "assets" / "mathjax" / "LICENSE").read_text(encoding="utf-8")
    fonts = list((site / "assets" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2").glob("*.woff"))
    assert len(fonts) > 10  # MathJax's TeX fonts, served beside it
    pages = list(site.rglob("*.html"))
    assert len(pages) > 15
    for page in pages:
        text = page.read_text(encoding="utf-8")
        assert not OUTSIDE.search(text), f"{page.relative_to(site)} loads {OUTSIDE.search(text).group(0)}"
        assert "fonts.googleapis" not in text and "fonts.gstatic" not in text, page  # theme.font: false
    model = (site / "model" / "index.html").read_text(encoding="utf-8")
    assert 'src="../assets/mathjax/tex-chtml.js"' in model and 'src="../javascripts/mathjax.js"' in model


def test_every_equation_of_the_model_page_is_maths() -> None:
    # the page holds no code block any more (its equations were Unicode text in them), and its displayed
    # equations are TeX blocks: at least one per equation group the page had as text (25 of them)
    text = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    assert "```" not in text
    blocks = re.findall(r"^\s*\$\$\n(.*?)\n\s*\$\$$", text, flags=re.MULTILINE | re.DOTALL)
    assert len(blocks) >= 25, len(blocks)
    for needle in (r"B(q)\,\ddot q", r"\frac{d\hat\Pi}{dt}", r"\nu_{lo,i}", r"\bar q_k", r"\ddot q_{model}"):
        assert any(needle in b for b in blocks), needle


def _chromium(prerequisite) -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        prerequisite("Chromium", "apt-get install chromium; .ci/run installs it")
    return found


@pytest.fixture(scope="module")
def served(site: Path) -> Iterator[str]:
    """The site over HTTP on the loopback (as ``mkdocs serve`` or any static server would serve it)."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def _flags(profile: Path) -> list[str]:
    return [
        *("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"),
        *("--disable-component-update", "--disable-sync", f"--user-data-dir={profile}"),
        # every host name but the loopback's resolves to nothing: a page that needed the network would fail
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
        "--virtual-time-budget=30000",
    ]


def test_every_page_typesets_every_formula_with_no_network(
    site: Path, served: str, tmp_path: Path, prerequisite
) -> None:
    chromium = _chromium(prerequisite)
    pages = {}
    for path in sorted(site.rglob("index.html")):
        marked = len(re.findall(r'class="arithmatex"', path.read_text(encoding="utf-8")))
        if marked:
            pages[path.parent.relative_to(site).as_posix()] = marked
    # the model page holds every formula of the model, inline and displayed; two guides have some too
    assert pages["model"] > 150 and {"guide/linearize", "guide/fmus-standalone"} <= set(pages), pages
    for page, marked in pages.items():
        dom = subprocess.run(
            [chromium, *_flags(tmp_path / "profile"), "--dump-dom", f"{served}/{page}/"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert dom.returncode == 0, dom.stderr[-2000:]
        typeset = dom.stdout.count("<mjx-container")
        assert typeset == marked, f"{page}: {typeset} of {marked} formulas typeset"
        assert "<mjx-merror" not in dom.stdout and "data-mjx-error" not in dom.stdout, f"{page}: a TeX error"


def test_the_install_commands_on_the_start_page_are_short_lines(site: Path) -> None:
    # one command a line, each short enough that the code block's copy button covers none of it
    index = (site / "index.html").read_text(encoding="utf-8")
    block = re.search(r"<pre\b.*?<code>(.*?)</code>", index[index.index('id="install"') :], flags=re.DOTALL)
    lines = html.unescape(re.sub(r"<[^>]+>", "", block.group(1))).strip().splitlines()
    assert lines[0] == "python3 -m venv .venv" and max(len(line) for line in lines) <= 40, lines


def test_the_model_page_and_the_start_page_render_offline(
    site: Path, served: str, tmp_path: Path, prerequisite
) -> None:
    """What a reader sees, drawn by Chromium with no network (kept in the test's folder; the pictures in
    docs/screenshots/ were taken the same way): the pages are drawn, not blank."""
    from PIL import Image

    chromium = _chromium(prerequisite)
    for page, name in (("model/", "model.png"), ("", "index.png")):
        shot = tmp_path / name
        proc = subprocess.run(
            [chromium, *_flags(tmp_path / "profile"), f"--screenshot={shot}", "--window-size=1280,1600",
             f"{served}/{page}"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
        with Image.open(shot) as image:
            colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 200, f"{name}: {len(colours or ())} colours"
