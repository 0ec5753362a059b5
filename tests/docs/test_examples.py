"""Every example script of the documentation runs, at a small size
(``VALUEWALK_EXAMPLES_SMALL=1``), so the docs cannot drift from the code.

The scripts run in the test process, as ``python script.py`` would run them (``__main__``, the
examples' folder first on the path and as the working directory), so that they share the
process's compiled programs instead of compiling all of theirs anew; one script runs as a
program of its own (``AS_PROGRAM``)."""

import os
import pathlib
import runpy
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).parents[2] / "examples"
SCRIPTS = sorted(path.name for path in EXAMPLES.glob("*.py") if not path.name.startswith("_"))
AS_PROGRAM = "compare_rationality.py"  # the others run in this process


def test_every_example_is_shown_in_the_docs():
    page = (EXAMPLES.parent / "docs" / "examples.md").read_text()
    assert SCRIPTS and all(f"../examples/{name}" in page for name in SCRIPTS)


@pytest.mark.parametrize("script", [name for name in SCRIPTS if name != AS_PROGRAM])
def test_example_runs(script, monkeypatch, capsys):
    monkeypatch.setenv("VALUEWALK_EXAMPLES_SMALL", "1")
    monkeypatch.chdir(EXAMPLES)
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.delitem(sys.modules, "_size", raising=False)  # it reads the size on import
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    assert capsys.readouterr().out.strip(), "an example prints what it found"
    assert sys.modules["_size"].SMALL


def test_an_example_runs_as_a_program():
    environment = {**os.environ, "VALUEWALK_EXAMPLES_SMALL": "1"}
    done = subprocess.run([sys.executable, AS_PROGRAM], cwd=EXAMPLES,
                          env=environment, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip(), "an example prints what it found"
