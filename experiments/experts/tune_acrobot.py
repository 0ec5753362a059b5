"""How ``ACROBOT_WEIGHTS`` of ``valuewalk.continuous.experts`` were found (run once, 2026-12-15).

The cross-entropy method over the weights ``w`` of the greedy policy ``torque = sign(w @ phi(s))``
(``phi``: ``valuewalk.continuous.experts.acrobot_features``), started at pure energy pumping
(``sign(theta2_dot)``), 12 rounds of 30 candidates scored on 30 episodes, the 6 best kept. The
rationality (2) was then chosen as the smallest of 1, 2, 4 whose Boltzmann expert averaged
better than -90 (an ad-hoc 200-episode check, not kept: 1: -90.8, 2: -85.9, 4: -83.7;
``valuewalk demos generate --env Acrobot-v1 --rationality R`` makes the same comparison);
``demos generate --trajectories 1000 --seed 0`` gives -87.1.

Usage: python experiments/experts/tune_acrobot.py   (about 2 minutes on one core)
"""

import gymnasium as gym
import numpy as np

from valuewalk.continuous.experts import acrobot_features, rollout


def mean_return(env, weights, episodes, seed):
    def policy(observation):
        return 2 if acrobot_features(observation) @ weights > 0 else 0

    return float(np.mean([rollout(env, policy, seed * 1000 + index)["return"]
                          for index in range(episodes)]))


def main():
    env = gym.make("Acrobot-v1")
    rng = np.random.default_rng(0)
    mean, sd = np.zeros(9), np.full(9, 0.5)
    mean[1] = 1.0  # energy pumping along the second joint
    for round_ in range(12):
        candidates = mean + sd * rng.standard_normal((30, 9))
        scores = np.array([mean_return(env, w, 30, seed=round_) for w in candidates])
        elite = candidates[np.argsort(scores)[-6:]]
        mean, sd = elite.mean(0), elite.std(0) + 0.05
        print(round_, scores.max(), mean_return(env, mean, 60, seed=99), np.round(mean, 2))
    print("weights:", np.round(mean, 2).tolist())


if __name__ == "__main__":
    main()
