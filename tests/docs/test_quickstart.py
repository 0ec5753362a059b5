"""The README's Python quickstart and ``make demo`` (``valuewalk gridworld --size 3``) compute one
posterior: the same rationality, the same demonstrations, the same draws for the same seed."""

import pathlib
import re

import arviz as az
import numpy as np

from valuewalk.cli import main

ROOT = pathlib.Path(__file__).parents[2]


def quickstart_code() -> str:
    readme = (ROOT / "README.md").read_text()
    found = re.search(r"## Quickstart: a finite MDP\n\n```python\n(.*?)```", readme, re.S)
    assert found, "the README has a Python quickstart for a finite MDP"
    return found.group(1)


def demo_command() -> list[str]:
    makefile = (ROOT / "Makefile").read_text()
    found = re.search(r"^demo:.*\n\t\$\(BIN\)/valuewalk (.*)$", makefile, re.M)
    assert found, "make demo runs one valuewalk command"
    return found.group(1).replace("$(SIZE)", "3").split()


def test_readme_quickstart_and_make_demo_give_one_posterior(tmp_path, capsys):
    namespace = {}
    exec(compile(quickstart_code(), "README quickstart", "exec"), namespace)
    printed = capsys.readouterr().out
    assert "converged auto: valuewalk" in printed  # says it converged and which sampler ran
    assert isinstance(namespace["posterior"], namespace["vw"].Posterior)
    library = namespace["posterior"].inference_data
    assert library.posterior.attrs["rationality"] == 1.0

    # the demo's command, through the CLI's entry in this process (sharing its programs)
    command = [arg if arg != "out" else str(tmp_path / "out") for arg in demo_command()]
    assert main([*command, "--no-progress"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    demos = namespace["demos"]
    assert f"{len(demos)} demonstration pairs" in first and "alpha = 1" in first
    cli = az.from_netcdf(tmp_path / "out" / "gridworld3_posterior.nc")
    assert cli.observed_data.sizes["pair"] == len(demos)
    # equal draws, to rounding (the data are arguments of the programs, which may have been
    # compiled for other data of the same shapes, or taken from the persistent cache); a
    # different rationality moves them by whole units (below)
    np.testing.assert_allclose(cli.posterior["reward"].values,
                               library.posterior["reward"].values, rtol=1e-10, atol=1e-12)

    # the negative control: the model at alpha 3 (the old library default) on the same
    # demonstrations gives another posterior, so the equality is not one of any two runs
    wrong = quickstart_code().replace("ModelConfig(rationality=alpha)",
                                      "ModelConfig(rationality=3.0)")
    assert wrong != quickstart_code()
    exec(compile(wrong, "README quickstart, alpha 3", "exec"), namespace)
    right_mean = library.posterior["reward"].mean(("chain", "draw")).values
    wrong = namespace["posterior"].inference_data
    wrong_mean = wrong.posterior["reward"].mean(("chain", "draw")).values
    mcse = np.hypot(az.mcse(library).reward.values, az.mcse(wrong).reward.values)
    assert np.max(np.abs(right_mean - wrong_mean) / mcse) > 10
