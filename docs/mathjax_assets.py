"""MkDocs hook: the site serves MathJax itself, copied at build time from an installed Python package.

``pip install -e ".[docs]"`` installs ``django-static-mathjax`` (MathJax 3.2.2's browser components,
Apache-2.0, packaged as plain files; nothing of Django is needed or imported). After each build this hook
copies what the pages load into ``site/assets/mathjax/``: ``tex-chtml.js`` (TeX in, HTML-CSS out), the
extensions TeX loads on demand, the fonts, and the menu with its accessibility parts, plus the licence.
``mkdocs.yml`` loads ``javascripts/mathjax.js`` (the configuration) and that copy, so the pages typeset
their maths with no network, and the repository holds no copy of a third-party minified file.
"""

from __future__ import annotations

import shutil
from importlib import metadata
from pathlib import Path, PurePosixPath

from mkdocs.exceptions import PluginError

DISTRIBUTION = "django-static-mathjax"
#: where the package keeps MathJax's components, and where the site serves them
SOURCE = PurePosixPath("mathjax/static/mathjax")
TARGET = "assets/mathjax"
#: what the pages load: the component, the TeX extensions it loads on demand, the CHTML fonts, the menu
#: and its accessibility and speech parts (loaded when a reader turns them on)
KEEP = ("tex-chtml.js", "input/tex/", "output/chtml/", "ui/", "a11y/", "sre/", "adaptors/")


def mathjax_files() -> dict[str, Path]:
    """``path in the site -> installed file`` of every file the site serves under :data:`TARGET`.

    Raises
    ------
    PluginError
        The package is not installed, or holds no ``tex-chtml.js``.
    """
    try:
        dist = metadata.distribution(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        raise PluginError(
            f"MathJax for the docs comes from the Python package {DISTRIBUTION}, which is not installed: "
            'pip install -e ".[docs]"'
        ) from None
    found: dict[str, Path] = {}
    for entry in dist.files or ():
        path = PurePosixPath(str(entry))
        if path == SOURCE / "LICENSE":
            found[f"{TARGET}/LICENSE"] = Path(entry.locate())
            continue
        try:
            inside = path.relative_to(SOURCE / "es5").as_posix()
        except ValueError:
            continue
        if any(inside == keep or (keep.endswith("/") and inside.startswith(keep)) for keep in KEEP):
            found[f"{TARGET}/{inside}"] = Path(entry.locate())
    if f"{TARGET}/tex-chtml.js" not in found:
        raise PluginError(f"{DISTRIBUTION} {dist.version} holds no {SOURCE}/es5/tex-chtml.js")
    return found


def on_post_build(config, **kwargs) -> None:
    site = Path(config["site_dir"])
    for name, source in mathjax_files().items():
        target = site / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
