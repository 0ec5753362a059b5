"""Every example script of the documentation runs, at a small size
(``VALUEWALK_EXAMPLES_SMALL=1``), so the docs cannot drift from the code."""

import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).parents[2] / "examples"
SCRIPTS = sorted(path.name for path in EXAMPLES.glob("*.py") if not path.name.startswith("_"))


def test_every_example_is_shown_in_the_docs():
    page = (EXAMPLES.parent / "docs" / "examples.md").read_text()
    assert SCRIPTS and all(f"../examples/{name}" in page for name in SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_runs(script):
    environment = {**os.environ, "VALUEWALK_EXAMPLES_SMALL": "1"}
    done = subprocess.run([sys.executable, script], cwd=EXAMPLES, env=environment,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip(), "an example prints what it found"
