"""From a continuous posterior to an apprentice and its return, in Python.

``vw.continuous.sample`` gives the posterior (a ``vw.Posterior``: its InferenceData and the
run's Q-model); ``apprentice_policy`` acts greedily in the posterior median of Q, and
``evaluate_policy`` plays it in the environment.
"""

from _size import pick

import valuewalk as vw

vw.enable_x64()

data = vw.continuous.generate_demonstrations("CartPole-v1", num_trajectories=pick(3, 1),
                                             seed=0, progress=False)
config = vw.continuous.ContinuousConfig(q_model="last-layer", hidden_sizes=(8,),
                                        map_steps=pick(2000, 200))  # CartPole's preset
chains = vw.ChainConfig(num_chains=4, num_warmup=pick(300, 20), num_samples=pick(300, 20),
                        progress=False)
posterior = vw.continuous.sample(data, 2, config, chains)  # 2 Discrete actions
diagnosis = vw.diagnose(posterior)
policy = vw.continuous.apprentice_policy(posterior)  # observations [B, 4] -> actions [B]
returns = vw.continuous.evaluate_policy("CartPole-v1", policy, episodes=pick(20, 2), seed=0,
                                        progress=False)
print(f"posterior {'converged' if diagnosis.converged else 'NOT CONVERGED'} "
      f"(max R-hat {diagnosis.max_rhat:.3f}, min ESS {diagnosis.min_ess:.0f}); "
      f"apprentice return {returns.mean():.1f} over {returns.size} episodes, the expert's "
      f"{data.returns.mean():.1f}")
