"""The optional extras: the tabular library and its commands run without gymnasium, Box2D and
Minari (``pip install valuewalk``), and a continuous command without them says in one line what
to install."""

import subprocess
import sys

from valuewalk.tabular.mdp.io import load_mdp

WITHOUT_CONTROL = """
import sys
for name in ("gymnasium", "minari", "Box2D"):
    sys.modules[name] = None  # import raises ImportError, as when not installed
from valuewalk.cli import main
code = main(["gridworld", "--size", "3", "--out", sys.argv[1], "--chains", "2", "--warmup", "30",
             "--samples", "20", "--max-tree-depth", "5", "--no-progress"])
assert code == 0, code
code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "2",
             "--out", sys.argv[1] + "/demos.npz", "--no-progress"])
assert code == 2, code
"""


def test_tabular_runs_without_the_control_extra_and_continuous_says_what_to_install(tmp_path):
    done = subprocess.run([sys.executable, "-c", WITHOUT_CONTROL, str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    for suffix in ("mdp.npz", "demos.npz", "posterior.nc", "true_reward.png",
                   "reward_histograms.png", "pairwise.png"):
        assert (tmp_path / f"gridworld3_{suffix}").exists()
    assert load_mdp(tmp_path / "gridworld3_mdp.npz").num_states == 9
    errors = [line for line in done.stderr.splitlines() if "error" in line]
    assert errors == ["valuewalk: error: this needs gymnasium, which is not installed: pip "
                      "install -e \".[control]\" from a checkout of valuewalk"]
