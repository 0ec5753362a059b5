"""Hand-kept lists of the docs stay complete: the architecture page names every module and
every benchmark script."""

import pathlib

ROOT = pathlib.Path(__file__).parents[2]


def test_the_architecture_page_names_every_module_and_benchmark():
    page = (ROOT / "docs" / "architecture.md").read_text()
    modules = [path for path in (ROOT / "src" / "valuewalk").rglob("*.py")
               if path.name != "__init__.py"]
    benchmarks = list((ROOT / "benchmarks").glob("*.py"))
    missing = [str(path.relative_to(ROOT)) for path in modules + benchmarks
               if path.name not in page]
    assert not missing, f"docs/architecture.md does not name {missing}"
