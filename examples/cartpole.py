"""CartPole in under five minutes: demonstrations from the scripted expert, continuous
ValueWalk with CartPole's default Q-model (the output layer of a frozen MAP network), and the
apprentice's return.

``vw.experiments.run_job`` is what ``valuewalk control run`` calls: it fits, evaluates the
apprentice and writes ``metrics.json`` and ``posterior.nc`` into ``out_dir``.
"""

import json
import tempfile

from _size import pick

import valuewalk as vw

vw.enable_x64()

out = tempfile.mkdtemp(prefix="valuewalk-cartpole-")
# the last 100 trajectories are held out for the test metrics (3 + 1 at the small size)
data = vw.continuous.generate_demonstrations("CartPole-v1", num_trajectories=pick(110, 4),
                                             seed=0, progress=False)
vw.continuous.save_transitions(f"{out}/cartpole.npz", data)
config = vw.experiments.JobConfig(
    env_id="CartPole-v1", method="valuewalk", demos_path=f"{out}/cartpole.npz",
    trajectories=pick(3, 1), held_out=pick(100, 1), out_dir=f"{out}/valuewalk",
    episodes=pick(100, 3),
    chains=vw.ChainConfig(num_chains=4, num_warmup=pick(300, 20), num_samples=pick(200, 20),
                          target_ess=pick(400.0, None), max_minutes=pick(4.0, 0.5),
                          progress=False),
    progress=False)
metrics = vw.experiments.run_job(config, report=print)
print(json.dumps({key: metrics[key] for key in (
    "mean_return", "test_log_likelihood", "converged", "max_rhat_reward", "min_ess_reward",
    "wall_time_s")}, indent=2))
