"""How ``ACROBOT_WEIGHTS`` of ``valuewalk.continuous.experts`` were found (run once, 2026-12-15).

The cross-entropy method over the weights ``w`` of the greedy policy ``torque = sign(w @ phi(s))``
(``phi``: ``valuewalk.continuous.experts.acrobot_features``), started at pure energy pumping
(``sign(theta2_dot)``), 12 rounds of 30 candidates scored on 30 episodes, the 6 best kept. The
rationality (2) was then chosen as the smallest of 1, 2, 4 whose Boltzmann expert averaged
better than -90 over 200 episodes (1: -90.8, 2: -85.9, 4: -83.7); ``demos generate
--trajectories 1000 --seed 0`` gives -87.1.

Usage: python experiments/experts/tune_acrobot.py   (about 2 minutes on one core)
"""

import gymnasium as gym
import numpy as np

from valuewalk.continuous.experts import acrobot_features


def mean_return(env, weights, episodes, seed):
    total = []
    for index in range(episodes):
        observation, _ = env.reset(seed=seed * 1000 + index)
        score = 0.0
        while True:
            action = 2 if acrobot_features(observation) @ weights > 0 else 0
            observation, reward, terminated, truncated, _ = env.step(action)
            score += reward
            if terminated or truncated:
                break
        total.append(score)
    return float(np.mean(total))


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
