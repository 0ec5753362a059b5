"""Apprentice policies from posterior draws, their evaluation, and held-out metrics.

* The ValueWalk apprentice acts greedily on a statistic over draws of ``Q_theta(s, .)``: the
  posterior median (the paper's choice), the mean, or a lower quantile (risk-averse).
* The posterior predictive of the expert's action is the average over draws of
  ``softmax(alpha Q_theta(s, .))``; BC and AVRIL give one probability table each.
* Held-out metrics on test trajectories: mean log-likelihood of the expert's actions and mean
  entropy of the predictive, each with a 90% bootstrap interval over test trajectories.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.continuous.data import Transitions
from valuewalk.core.errors import InputError

MAX_DRAWS = 500


def thinned_draws(theta: np.ndarray, max_draws: int = MAX_DRAWS) -> np.ndarray:
    """``[D, P]``: at most ``max_draws`` draws of ``theta [C, N, P]``, evenly spaced, chains
    pooled."""
    flat = theta.reshape(-1, theta.shape[-1])
    return flat[np.linspace(0, flat.shape[0] - 1, min(max_draws, flat.shape[0])).astype(int)]


def posterior_q_fn(q_values_fn, unravel, theta: np.ndarray) -> Callable[[jax.Array], jax.Array]:
    """``observations [B, d] -> Q [D, B, A]`` for the thinned draws of ``theta [C, N, P]``."""
    draws = jnp.asarray(thinned_draws(theta))
    return jax.jit(lambda obs: jax.vmap(lambda flat: q_values_fn(unravel(flat), obs))(draws))


def greedy_action_fn(posterior_q, statistic: str = "median", quantile: float = 0.1):
    """``observations [B, d] -> actions [B]``: argmax over actions of a statistic of ``Q``
    over draws."""
    if statistic not in ("median", "mean", "quantile"):
        raise InputError(f"apprentice statistic must be median, mean or quantile, got {statistic}")

    @jax.jit
    def act(observations):
        q_values = posterior_q(observations)  # [D, B, A]
        if statistic == "median":
            summary = jnp.median(q_values, axis=0)
        elif statistic == "mean":
            summary = q_values.mean(axis=0)
        else:
            summary = jnp.quantile(q_values, quantile, axis=0)
        return jnp.argmax(summary, axis=-1)

    return lambda observations: np.asarray(act(jnp.asarray(observations, dtype=jnp.float64)))


def predictive_probabilities_fn(posterior_q, rationality: float):
    """``observations [B, d] -> [B, A]``: mean over draws of ``softmax(alpha Q)``."""
    return jax.jit(lambda obs: jax.nn.softmax(rationality * posterior_q(obs), axis=-1).mean(0))


def evaluate_policy(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int,
                    seed: int, progress: bool = True) -> np.ndarray:
    """Returns ``[episodes]`` of the batched policy ``act(observations [B, d]) -> [B]``.

    Episode ``i`` is reset with seed ``10**6 + seed * 10**4 + i`` (disjoint from the
    demonstration seeds). All episodes run side by side, one environment each, with one policy
    call per time step instead of one per episode-step. That call always gets all ``episodes``
    observations (finished episodes keep their last one, and their actions are ignored), so a
    compiled policy sees one shape.
    """
    import gymnasium as gym

    envs = [gym.make(env_id) for _ in range(episodes)]
    observations = [env.reset(seed=10**6 + seed * 10**4 + index)[0]
                    for index, env in enumerate(envs)]
    returns = np.zeros(episodes)
    running = list(range(episodes))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=episodes, desc="evaluation episodes", unit="episode")
    while running:
        actions = act(np.stack(observations))
        still = []
        for index in running:
            observation, reward, terminated, truncated, _ = envs[index].step(int(actions[index]))
            returns[index] += float(reward)
            observations[index] = observation
            if terminated or truncated:
                envs[index].close()
                if bar is not None:
                    bar.update(1)
            else:
                still.append(index)
        running = still
    if bar is not None:
        bar.close()
    return returns


def held_out_metrics(probabilities_fn, test: Transitions, seed: int = 0,
                     num_bootstrap: int = 2000, batch: int = 4096) -> dict:
    """Mean test log-likelihood and predictive entropy with 90% bootstrap intervals.

    The bootstrap resamples whole test trajectories (pairs within one are not independent).
    """
    probabilities = np.concatenate([
        np.asarray(probabilities_fn(jnp.asarray(test.observations[i:i + batch])))
        for i in range(0, len(test), batch)])
    probabilities = np.clip(probabilities, 1e-300, 1.0)
    log_likelihood = np.log(probabilities[np.arange(len(test)), test.actions])
    entropy = -np.sum(probabilities * np.log(probabilities), axis=1)
    rng = np.random.default_rng(seed)
    sums = np.zeros((2, test.num_episodes))
    np.add.at(sums[0], test.episode, log_likelihood)
    np.add.at(sums[1], test.episode, entropy)
    counts = np.bincount(test.episode, minlength=test.num_episodes)
    resampled = rng.integers(test.num_episodes, size=(num_bootstrap, test.num_episodes))
    boot = sums[:, resampled].sum(axis=2) / counts[resampled].sum(axis=1)  # [2, B]
    intervals = np.percentile(boot, [5, 95], axis=1)  # [2 quantiles, 2 metrics]
    return {
        "test_log_likelihood": float(log_likelihood.mean()),
        "test_log_likelihood_ci": [float(intervals[0, 0]), float(intervals[1, 0])],
        "predictive_entropy": float(entropy.mean()),
        "predictive_entropy_ci": [float(intervals[0, 1]), float(intervals[1, 1])],
    }
