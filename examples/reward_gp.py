"""The reward beyond the demonstrations: a Gaussian process fitted to a continuous posterior's
reward draws predicts the reward (mean, sd, quantiles, draws) at any state and action.

The posterior comes from a short CartPole run (one trajectory); the prediction is made along a
line of pole angles, the other state coordinates at their mean.
"""

import numpy as np
from _size import pick

import valuewalk as vw

vw.enable_x64()

data = vw.continuous.generate_demonstrations("CartPole-v1", num_trajectories=1, seed=0,
                                             progress=False)
model = vw.continuous.ContinuousConfig(hidden_sizes=(16,), map_steps=pick(2000, 200))
chains = vw.ChainConfig(num_chains=2, num_warmup=pick(300, 20), num_samples=pick(300, 20),
                        progress=False)
posterior = vw.continuous.sample(data, 2, model, chains)

gp = vw.continuous.reward_gp_from_posterior(posterior)
states = np.tile(data.observations.mean(axis=0), (7, 1))
states[:, 2] = np.linspace(-0.2, 0.2, 7)  # pole angle
prediction = gp.predict_reward(states, np.ones(7, dtype=int))
for angle, mean, sd in zip(states[:, 2], prediction.mean, prediction.sd):
    print(f"pole angle {angle:+.2f}: reward {mean:+.3f} +- {sd:.3f}")
