"""The public API: importing valuewalk changes nothing; float64 is asked for, not imposed;
generated Markdown sections leave hand-written text alone, and concurrent writers keep each
other's sections."""

import os
import subprocess
import sys

import pytest

import valuewalk as vw
from valuewalk.core.errors import InputError
from valuewalk.core.sections import replace_section, write_section

CLEAN_IMPORT = """
import os, sys
os.environ.pop("OPENBLAS_NUM_THREADS", None)
import valuewalk as vw
assert "jax" not in sys.modules and "numpy" not in sys.modules, "import loaded heavy modules"
assert "OPENBLAS_NUM_THREADS" not in os.environ, "import set a thread option"
import jax
assert not jax.config.jax_enable_x64, "import switched on float64"
mdp, reward = vw.tabular.gridworld(2)
demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 5, 1.0)
try:
    vw.tabular.sample(mdp, demos)
except vw.InputError as error:
    print(error)
else:
    raise AssertionError("sampled in float32")
"""


def test_import_has_no_side_effects_and_sampling_asks_for_x64():
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    done = subprocess.run([sys.executable, "-c", CLEAN_IMPORT], capture_output=True, text=True,
                          env=env)
    assert done.returncode == 0, done.stderr
    assert "call valuewalk.enable_x64()" in done.stdout


@pytest.mark.parametrize("namespace", ["valuewalk", "valuewalk.tabular", "valuewalk.continuous",
                                       "valuewalk.data", "valuewalk.experiments"])
def test_every_public_name_is_the_object_its_module_defines(namespace):
    """Each name a namespace lists resolves, to the object of that name in the module its map
    names (a wrong module raises here), and an unknown name is refused."""
    import importlib

    module = importlib.import_module(namespace)
    for name, home in module._API.items():
        assert getattr(module, name) is getattr(importlib.import_module(home), name), name
    assert set(module._API) <= set(module.__all__) <= set(dir(module)) | {"__version__"}
    with pytest.raises(AttributeError):
        module.no_such_name  # noqa: B018


def test_functions_named_like_their_modules_stay_functions():
    """``gridworld`` and ``random_mdp`` share their modules' names: importing the module must
    not turn the namespace's name into the module."""
    import importlib

    importlib.import_module("valuewalk.tabular.mdp.gridworld")
    importlib.import_module("valuewalk.tabular.mdp.random_mdp")
    assert callable(vw.tabular.gridworld) and callable(vw.tabular.random_mdp)
    assert vw.tabular.gridworld.__module__ == "valuewalk.tabular.mdp.gridworld"


def test_the_earlier_flat_names_and_module_paths_are_gone():
    """There was no release: the flat names (``vw.sample_posterior``) and the moved module
    paths were removed, not kept with a warning."""
    import importlib

    for name in ("sample_posterior", "Transitions", "reward_summary", "run_chains"):
        with pytest.raises(AttributeError):
            getattr(vw, name)
    for path in ("valuewalk.continuous.data", "valuewalk.tabular.demos",
                 "valuewalk.continuous.minari_format"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(path)
    for namespace, names in ((vw.tabular, ("sample_posterior", "sample_policywalk",
                                           "sample_policywalk_hmc", "sample_avril",
                                           "run_method", "sample_to_file")),
                             (vw.continuous, ("sample_continuous",))):
        for name in names:  # one sample a domain; the variants are the modules' own
            with pytest.raises(AttributeError):
                getattr(namespace, name)


def test_sections_rewrite_only_their_own_text(tmp_path):
    document = "# Results\n\nhand-written analysis\n"
    once = replace_section(document, "speed", "| a |\n")
    assert once.startswith(document.rstrip()) and "| a |" in once
    twice = replace_section(once + "\nmore hand-written text\n", "speed", "| b |\n")
    assert "| a |" not in twice and "| b |" in twice
    assert "hand-written analysis" in twice and "more hand-written text" in twice
    path = tmp_path / "RESULTS.md"
    path.write_text(twice)
    write_section(path, "other", "x")
    assert path.read_text().count("<!-- begin ") == 2 and "more hand-written text" in \
        path.read_text()
    with pytest.raises(InputError, match="no end marker"):
        replace_section("<!-- begin speed -->\nno end", "speed", "y")


WRITER = """
import sys
from valuewalk.core.sections import write_section
for i in range(300):
    write_section(sys.argv[1], sys.argv[2], f"{sys.argv[2]} {i}")
"""


def test_two_processes_writing_sections_of_one_file_keep_both(tmp_path):
    """Two benchmarks rewrite their sections of one RESULTS.md at once: neither is lost."""
    path = tmp_path / "RESULTS.md"
    path.write_text("# Results\n")
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), name])
               for name in ("first", "second")]
    assert [writer.wait(timeout=120) for writer in writers] == [0, 0]
    text = path.read_text()
    assert "first 299" in text and "second 299" in text and text.startswith("# Results")


LIBRARY = ("valuewalk.core", "valuewalk.data", "valuewalk.tabular", "valuewalk.continuous")


@pytest.mark.parametrize("package, allowed", [
    ("core", ("valuewalk.core",)), ("data", ("valuewalk.core", "valuewalk.data")),
    ("tabular", LIBRARY), ("continuous", LIBRARY)])
def test_the_lower_layers_import_nothing_above_them(package, allowed):
    """``core`` imports only itself and ``data`` only ``core`` and itself, at the top of a
    module or inside a function: no environment, no tabular or continuous code below them; the
    library (``tabular``, ``continuous``) imports neither the experiments nor the CLI."""
    import ast
    import pathlib

    root = pathlib.Path(vw.__file__).parent / package
    found = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([alias.name for alias in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            found += [(path.name, name) for name in names if name.startswith("valuewalk")
                      and not name.startswith(allowed)]
    assert found == []
