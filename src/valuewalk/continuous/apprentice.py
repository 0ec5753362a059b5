"""Apprentice policies from posterior draws, their evaluation, and held-out metrics.

* The ValueWalk apprentice acts greedily on a statistic over draws of ``Q_theta(s, .)``: the
  posterior median (the paper's choice), the mean, or a lower quantile (risk-averse).
* The posterior predictive of the expert's action is the average over draws of
  ``softmax(alpha Q_theta(s, .))``; BC and AVRIL give one probability table each.
* Held-out metrics on test trajectories: mean log-likelihood of the expert's actions and mean
  entropy of the predictive, each with a 90% bootstrap interval over test trajectories.
* Box actions: the apprentice maximises the statistic of ``Q_theta(s, a)`` over a dense action
  set (a regular grid over the box); the held-out log-likelihood is a density over the box,
  with the Boltzmann normaliser estimated on the run's own fixed action set, as in the
  likelihood it was fitted with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions

__all__ = [
    "APPRENTICE_STATISTICS", "MAX_DRAWS", "thinned_draws", "posterior_q_fn", "greedy_action_fn",
    "box_greedy_action_fn", "box_log_likelihood_fn", "predictive_probabilities_fn",
    "evaluate_policy", "Rollouts", "rollouts", "held_out_metrics", "held_out_box_metrics",
    "BOX_APPRENTICE_GRID", "apprentice_policy",
]

BOX_APPRENTICE_GRID = 21  # grid points per action dimension of the Box apprentice (dense_set)

# the statistics over posterior draws an apprentice may act on (greedy_action_fn)
APPRENTICE_STATISTICS = ("median", "mean", "quantile")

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


def _check_statistic(statistic: str) -> None:
    if statistic not in APPRENTICE_STATISTICS:
        raise InputError(f"apprentice statistic must be one of {', '.join(APPRENTICE_STATISTICS)}"
                         f", got {statistic}")


def _over_draws(q_values: jax.Array, statistic: str, quantile: float) -> jax.Array:
    """The apprentice's statistic of ``q_values [D, ...]`` over draws (axis 0)."""
    if statistic == "median":
        return jnp.median(q_values, axis=0)
    if statistic == "mean":
        return q_values.mean(axis=0)
    return jnp.quantile(q_values, quantile, axis=0)


def greedy_action_fn(posterior_q, statistic: str = "median", quantile: float = 0.1):
    """``observations [B, d] -> actions [B]``: argmax over actions of a statistic of ``Q``
    over draws."""
    _check_statistic(statistic)

    @jax.jit
    def act(observations):
        q_values = posterior_q(observations)  # [D, B, A]
        return jnp.argmax(_over_draws(q_values, statistic, quantile), axis=-1)

    return lambda observations: np.asarray(act(jnp.asarray(observations, dtype=jnp.float64)))


def box_greedy_action_fn(target, theta: np.ndarray, dense_actions: np.ndarray,
                         statistic: str = "median", quantile: float = 0.1,
                         max_draws: int = 100):
    """Box actions: ``observations [B, d] -> actions [B, k]``, the action of ``dense_actions
    [J, k]`` that maximises a statistic over draws of ``Q_theta(s, a)`` (median, mean or a lower
    quantile). One state at a time, so memory stays at ``[D, J, hidden]``."""
    _check_statistic(statistic)
    draws = jnp.asarray(thinned_draws(theta, max_draws))
    dense = jnp.asarray(dense_actions)

    def one(observation):
        q_values = jax.vmap(lambda flat: target.q_on_set(target.unravel(flat), observation,
                                                         dense))(draws)  # [D, J]
        return dense[jnp.argmax(_over_draws(q_values, statistic, quantile))]

    act = jax.jit(lambda observations: jax.lax.map(one, observations))
    return lambda observations: np.asarray(act(jnp.asarray(observations, dtype=jnp.float64)))


def box_log_likelihood_fn(target, theta: np.ndarray, max_draws: int = MAX_DRAWS):
    """Box actions: ``(observations [B, d], actions [B, k]) -> [B]``, the log posterior
    predictive density of the actions, ``log mean_d exp(alpha Q_d(s, a) - log Z_d(s))``, with
    ``Z`` estimated on the run's own fixed normaliser set (as in the likelihood)."""
    from valuewalk.continuous.box_actions import log_normaliser

    draws = jnp.asarray(thinned_draws(theta, max_draws))
    alpha, log_volume = target.config.rationality, target.box.log_volume
    action_set = jnp.asarray(target.action_set)

    def one_draw(flat, observations, actions):
        params = target.unravel(flat)
        return alpha * target.q_pairs(params, observations, actions) - log_normaliser(
            alpha, target.q_on_set(params, observations, action_set), log_volume)

    @jax.jit
    def log_predictive(observations, actions):
        # one draw at a time: memory [B, J, hidden], not [D, B, J, hidden]
        per_draw = jax.lax.map(lambda flat: one_draw(flat, observations, actions), draws)
        return jax.scipy.special.logsumexp(per_draw, axis=0) - jnp.log(draws.shape[0])

    return lambda observations, actions: np.asarray(log_predictive(
        jnp.asarray(observations, dtype=jnp.float64), jnp.asarray(actions, dtype=jnp.float64)))


def apprentice_policy(run, statistic: str = "median", quantile: float = 0.1,
                      posterior_q=None):
    """The apprentice of a continuous ValueWalk run (the
    :class:`~valuewalk.core.posterior.Posterior` of :func:`valuewalk.continuous.sample`, or
    its ``run``): ``observations [B, d] ->
    actions [B]`` (Discrete) or ``[B, k]`` (Box, maximised over a grid of
    ``BOX_APPRENTICE_GRID`` points a dimension), greedy in a statistic of the posterior's Q
    (``median``, the paper's; ``mean``; or the ``quantile``, risk-averse). Evaluate it with
    :func:`evaluate_policy`. Discrete actions: ``posterior_q`` (of :func:`posterior_q_fn`)
    where the caller has it already, so that it is compiled once."""
    from valuewalk.core.posterior import Posterior

    if isinstance(run, Posterior):
        if run.run is None:
            raise InputError("this posterior holds no continuous ValueWalk run (a tabular "
                             "posterior, or one read back from a file)")
        run = run.run
    target = run.target
    if target.box is None:
        if posterior_q is None:
            posterior_q = posterior_q_fn(target.q_values_fn, target.unravel, run.theta)
        return greedy_action_fn(posterior_q, statistic, quantile)
    return box_greedy_action_fn(target, run.theta, target.box.dense_set(BOX_APPRENTICE_GRID),
                                statistic, quantile)


def predictive_probabilities_fn(posterior_q, rationality: float):
    """``observations [B, d] -> [B, A]``: mean over draws of ``softmax(alpha Q)``."""
    return jax.jit(lambda obs: jax.nn.softmax(rationality * posterior_q(obs), axis=-1).mean(0))


def evaluate_policy(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int,
                    seed: int, progress: bool = True) -> np.ndarray:
    """Returns ``[episodes]`` of the batched policy ``act(observations [B, d]) -> [B]`` (or
    ``[B, k]`` for Box actions); see :func:`rollouts`."""
    return rollouts(env_id, act, episodes, seed, progress).returns


class Rollouts(NamedTuple):
    """``returns [E]``; ``hazard [E]`` True where a step's ``info["hazard"]`` was (False for
    environments without it); ``paths``: each episode's observations ``[T_e + 1, d]``."""

    returns: np.ndarray
    hazard: np.ndarray
    paths: list


def rollouts(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int, seed: int,
             progress: bool = True) -> Rollouts:
    """Run the batched policy ``act(observations [B, d]) -> actions [B] or [B, k]``.

    Episode ``i`` is reset with seed ``10**6 + seed * 10**4 + i`` (disjoint from the
    demonstration seeds). All episodes run side by side, one environment each, with one policy
    call per time step instead of one per episode-step. That call always gets all ``episodes``
    observations (finished episodes keep their last one, and their actions are ignored), so a
    compiled policy sees one shape.
    """
    from valuewalk.continuous.environments import make_env

    envs = [make_env(env_id) for _ in range(episodes)]
    observations = [env.reset(seed=10**6 + seed * 10**4 + index)[0]
                    for index, env in enumerate(envs)]
    paths = [[observation] for observation in observations]
    returns = np.zeros(episodes)
    hazard = np.zeros(episodes, bool)
    running = list(range(episodes))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=episodes, desc="evaluation episodes (compiling)", unit="episode")
    first_call = True
    while running:
        actions = np.asarray(act(np.stack(observations)))
        if first_call and bar is not None:  # the policy compiled: rates and ETAs start here
            bar.set_description_str("evaluation episodes", refresh=False)
            bar.reset(total=episodes)
        first_call = False
        still = []
        for index in running:
            action = actions[index] if actions.ndim == 2 else int(actions[index])
            observation, reward, terminated, truncated, info = envs[index].step(action)
            returns[index] += float(reward)
            hazard[index] |= bool(info.get("hazard", False))
            observations[index] = observation
            paths[index].append(observation)
            if terminated or truncated:
                envs[index].close()
                if bar is not None:
                    bar.update(1)
            else:
                still.append(index)
        running = still
    if bar is not None:
        bar.close()
    return Rollouts(returns, hazard, [np.asarray(path) for path in paths])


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
    return _bootstrap({"test_log_likelihood": log_likelihood, "predictive_entropy": entropy},
                      test, seed, num_bootstrap)


def held_out_box_metrics(log_likelihood_fn, test: Transitions, seed: int = 0,
                         num_bootstrap: int = 2000, batch: int = 4096) -> dict:
    """Box actions: the mean test log-likelihood (a density over the action box, normaliser on
    the run's fixed action set) with its 90% bootstrap interval. The predictive entropy is not
    computed for Box actions (NaN)."""
    log_likelihood = np.concatenate([
        log_likelihood_fn(test.observations[i:i + batch], test.actions[i:i + batch])
        for i in range(0, len(test), batch)])
    result = _bootstrap({"test_log_likelihood": log_likelihood}, test, seed, num_bootstrap)
    return {**result, "predictive_entropy": float("nan"),
            "predictive_entropy_ci": [float("nan"), float("nan")]}


def _bootstrap(per_pair: dict, test: Transitions, seed: int, num_bootstrap: int) -> dict:
    """Each metric's mean over pairs and its 90% interval, resampling whole trajectories."""
    rng = np.random.default_rng(seed)
    counts = np.bincount(test.episode, minlength=test.num_episodes)
    resampled = rng.integers(test.num_episodes, size=(num_bootstrap, test.num_episodes))
    result = {}
    for name, values in per_pair.items():
        sums = np.zeros(test.num_episodes)
        np.add.at(sums, test.episode, values)
        boot = sums[resampled].sum(axis=1) / counts[resampled].sum(axis=1)
        low, high = np.percentile(boot, [5, 95])
        result[name] = float(values.mean())
        result[f"{name}_ci"] = [float(low), float(high)]
    return result
