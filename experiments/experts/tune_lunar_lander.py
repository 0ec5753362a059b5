"""How ``LUNAR_LANDER_GAINS`` of ``valuewalk.continuous.experts`` were found (run once,
2026-12-15).

The cross-entropy method over the ten gains of the Boltzmann heuristic
(``valuewalk.continuous.experts.lunar_lander_preferences``) at rationality 100, started at
gymnasium's heuristic (which averaged 256.8 over 300 episodes as this Boltzmann expert), 15
rounds of 24 candidates scored on 24 episodes, the 5 best kept; the last round's mean,
rounded to two decimals, is the preset. ``demos generate --trajectories 1000 --seed 0`` gives
279.1 ± 37.0. (An ad-hoc 60-episode check of the untuned heuristic, not kept, gave 111 at
rationality 30, 247 at 60 and 261 at 100: 100 is the least rational setting tried that keeps
the paper's level. ``valuewalk demos generate --env LunarLander-v3 --rationality R`` makes the
same comparison with the tuned gains.)

Usage: python experiments/experts/tune_lunar_lander.py   (about 3 minutes on one core)
"""

import gymnasium as gym
import numpy as np

from valuewalk.continuous import experts

RATIONALITY = 100.0
HEURISTIC = np.array([0.5, 1.0, 0.4, 0.55, 0.5, 1.0, 0.5, 0.5, 0.05, 0.5])


def mean_return(env, gains, episodes, seed):
    experts.LUNAR_LANDER_GAINS = gains  # the preferences read the module's gains
    rng = np.random.default_rng(seed)

    def policy(observation):
        return experts.boltzmann_action(experts.lunar_lander_preferences(observation, env),
                                        RATIONALITY, rng)

    return float(np.mean([experts.rollout(env, policy, seed * 1000 + index)["return"]
                          for index in range(episodes)]))


def main():
    env = gym.make("LunarLander-v3")
    rng = np.random.default_rng(0)
    mean, sd = HEURISTIC.copy(), 0.2 * HEURISTIC
    for round_ in range(15):
        candidates = np.abs(mean + sd * rng.standard_normal((24, len(mean))))
        scores = np.array([mean_return(env, g, 24, seed=round_) for g in candidates])
        elite = candidates[np.argsort(scores)[-5:]]
        mean, sd = elite.mean(0), elite.std(0) + 0.02 * HEURISTIC
        print(round_, scores.max(), mean_return(env, mean, 60, seed=99), np.round(mean, 3))
    print("gains:", np.round(mean, 2).tolist())


if __name__ == "__main__":
    main()
