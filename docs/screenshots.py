"""Open every page of the documentation site in a real browser and keep a screenshot of each.

Builds the site with a local copy of MathJax (so that its formulas render without a network:
``npm pack mathjax@3``, or ``--mathjax PATH`` to a ``tex-svg.js``), then takes one headless
Chromium screenshot per page into ``docs/_build/screenshots/PAGE.png``. A person looks at them;
nothing here asserts. Needs Chromium (Debian: ``apt-get install chromium``) and, without
``--mathjax``, npm.

Usage: python docs/screenshots.py [--mathjax tex-svg.js] [--height 2400] [--pages a,b]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tarfile
import tempfile

DOCS = pathlib.Path(__file__).resolve().parent
BUILD = DOCS / "_build" / "offline"
SHOTS = DOCS / "_build" / "screenshots"


def local_mathjax(folder: pathlib.Path) -> pathlib.Path:
    """MathJax 3's self-contained SVG bundle, from the npm registry into ``folder``."""
    subprocess.run(["npm", "pack", "mathjax@3", "--silent"], cwd=folder, check=True,
                   capture_output=True)
    archive = next(folder.glob("mathjax-*.tgz"))
    with tarfile.open(archive) as tar:
        tar.extract("package/es5/tex-svg.js", folder, filter="data")
    return folder / "package" / "es5" / "tex-svg.js"


def browser() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return name
    raise SystemExit("no Chromium on PATH (Debian: apt-get install chromium)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mathjax", help="a MathJax 3 tex-svg.js (default: npm pack)")
    parser.add_argument("--height", type=int, default=2400)
    parser.add_argument("--pages", help="page names without .html (default: every page)")
    args = parser.parse_args(argv)
    chrome = browser()
    with tempfile.TemporaryDirectory() as scratch:
        mathjax = pathlib.Path(args.mathjax) if args.mathjax else local_mathjax(
            pathlib.Path(scratch))
        environment = {**os.environ, "VALUEWALK_DOCS_MATHJAX": str(mathjax.resolve())}
        subprocess.run([sys.executable, "-m", "sphinx", "-q", "-b", "html", str(DOCS),
                        str(BUILD)], check=True, env=environment)
    pages = sorted(path for path in BUILD.rglob("*.html")
                   if not path.relative_to(BUILD).parts[0].startswith(("_", "genindex",
                                                                       "search", "py-modindex")))
    if args.pages:
        wanted = set(args.pages.split(","))
        pages = [page for page in pages
                 if str(page.relative_to(BUILD).with_suffix("")) in wanted]
    SHOTS.mkdir(parents=True, exist_ok=True)
    for page in pages:
        name = str(page.relative_to(BUILD).with_suffix("")).replace(os.sep, "-")
        target = SHOTS / f"{name}.png"
        subprocess.run([chrome, "--headless", "--no-sandbox", "--disable-gpu",
                        "--hide-scrollbars", f"--window-size=1280,{args.height}",
                        "--virtual-time-budget=8000", f"--screenshot={target}",
                        page.as_uri()], check=True, capture_output=True, timeout=120)
        print(f"wrote {target}")


if __name__ == "__main__":
    main()
