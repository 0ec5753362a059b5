"""AVRIL (Chan & van der Schaar 2021) in its tabular form, and MB-AVRIL (paper Appendix C.2).

Parameters: a Q-value per state-action pair ``q [S, A]`` and a Gaussian ``q(R) = N(mean,
std^2)`` per reward entry (``[S]`` or ``[S, A]``). The objective (minimised) is, as in the
authors' code, a sum of one term per demonstrated pair and one per TD pair ``(s, a, x)``:

    - sum_n log softmax(alpha Q(s_n, .))[a_n]                                (action likelihood)
    + sum_{(s, a, x) in T} [ KL(q(R_s) || prior)                              (KL to the prior)
                             - td_weight * log N(Q(s, a) - c(s) x; mean_s, std_s^2) ]  (TD term)

* AVRIL: ``T`` holds the demonstrated transitions, ``(s_n, a_n)`` followed within its episode by
  ``(s_{n+1}, a_{n+1})``, with ``x = Q(s_{n+1}, a_{n+1})``. The public code drops the discount
  here; we use ``c(s) = gamma (1 - terminal(s))``. A state never demonstrated gets no gradient:
  its q(R) stays at its initial value, which is the prior.
* MB-AVRIL: ``T`` holds every state-action pair, with the true expected next-state value
  ``x = sum_s' P(s'|s,a) max_a' Q(s', a')`` (the Bellman optimality equation the Boltzmann model
  assumes), so every reward is tied to the demonstrations through the MDP.

The KL is counted once per TD pair, as in the authors' code. This is what keeps the fit
proper: each pair's ``-log std`` from the KL cancels the ``+log std`` of its TD term, so ``std``
settles at the spread of a state's TD residuals instead of collapsing to zero, which is what a KL
counted once per state would do to any state with two or more pairs. A state whose residuals can
all be fitted exactly still drives ``std`` to its floor (``exp(MIN_LOG_STD)``); it is reported.

The variational posterior is Gaussian by construction; :func:`fit_tabular_avril` returns its
mean and standard deviation and :func:`sample_avril` writes draws from it in the same file
layout as the MCMC methods.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.scipy.stats import norm

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.likelihood import (
    demonstrated_pairs,
    likelihood_groups,
    per_pair_of_q_draws,
    q_star_draws,
)
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.bellman import SparseMDP, expected_next
from valuewalk.tabular.model import ModelConfig
from valuewalk.tabular.results import tabular_inference_data

__all__ = [
    "AvrilConfig", "gaussian_kl_to_prior", "successor_pairs", "MIN_LOG_STD", "avril_objective",
    "initial_params", "fit_tabular_avril", "sample_avril",
]


@dataclass(frozen=True)
class AvrilConfig:
    """Settings of the (MB-)AVRIL fit; the draws written follow the chain config's shape.

    Attributes
    ----------
    model_based : MB-AVRIL (KL over all states, TD term over all pairs with the true expected
        next-state value) instead of AVRIL.
    num_steps : full-batch Adam steps.
    learning_rate : Adam step size.
    td_weight : weight lambda of the TD term (1 in AVRIL).
    """

    model_based: bool = option(False, "MB-AVRIL", cli=False)
    num_steps: int = option(20_000, "full-batch Adam steps")
    learning_rate: float = option(1e-2, "Adam learning rate")
    td_weight: float = option(1.0, "weight of the TD term")

    def __post_init__(self) -> None:
        if int(self.num_steps) < 1:
            raise InputError("AVRIL steps must be at least 1")
        for name in ("learning_rate", "td_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name.replace('_', ' ')} must be positive, got {value}")


def gaussian_kl_to_prior(mean, std, prior: str, prior_mean: float, prior_std: float):
    """Elementwise ``KL(N(mean, std^2) || prior)`` for a Normal or Laplace (sd ``prior_std``)."""
    if prior == "normal":
        return (jnp.log(prior_std / std) + (std**2 + (mean - prior_mean) ** 2) / (2 * prior_std**2)
                - 0.5)
    if prior == "laplace":
        scale = prior_std / math.sqrt(2.0)
        offset = mean - prior_mean
        # E|X - m| for X ~ N(mean, std^2)
        absolute = (std * math.sqrt(2 / math.pi) * jnp.exp(-(offset**2) / (2 * std**2))
                    + offset * (1 - 2 * norm.cdf(-offset / std)))
        entropy = 0.5 * jnp.log(2 * math.pi * math.e * std**2)
        return jnp.log(2 * scale) + absolute / scale - entropy
    raise InputError(f"AVRIL supports the normal and laplace priors, got {prior!r}")


def successor_pairs(demos: Demonstrations) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(n, n + 1)`` of consecutive pairs within one episode (one episode if unknown)."""
    episode = demos.episode if demos.episode is not None else np.zeros(len(demos), np.int64)
    current = np.arange(len(demos) - 1)
    same = episode[1:] == episode[:-1]
    return current[same], current[same] + 1


MIN_LOG_STD = -7.0


def avril_objective(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig,
                    config: AvrilConfig):
    """``params -> scalar`` loss (negative ELBO) with ``params = {"q", "mean", "log_std"}``."""
    demos.check_against(mdp.num_states, mdp.num_actions)
    alpha = model.rationality
    states, actions = jnp.asarray(demos.states), jnp.asarray(demos.actions)
    live = jnp.asarray(~mdp.terminal[demos.states], dtype=jnp.float64)  # terminal pairs dropped
    continuation = jnp.asarray(mdp.continuation)
    sparse = SparseMDP.from_mdp(mdp)
    state_reward = model.reward_type == "state"
    if config.model_based:
        td_states = jnp.repeat(jnp.arange(mdp.num_states), mdp.num_actions)
        td_actions = jnp.tile(jnp.arange(mdp.num_actions), mdp.num_states)
    else:
        current, following = (jnp.asarray(i) for i in successor_pairs(demos))
        td_states, td_actions = states[current], actions[current]

    def loss(params):
        q_values = params["q"]
        log_policy = jax.nn.log_softmax(alpha * q_values[states], axis=-1)
        log_likelihood = jnp.sum(live * log_policy[jnp.arange(states.shape[0]), actions])
        if config.model_based:
            next_values = expected_next(sparse, q_values.max(axis=-1))[td_states, td_actions]
        else:
            next_values = q_values[states[following], actions[following]]
        residual = q_values[td_states, td_actions] - continuation[td_states] * next_values
        index = (td_states,) if state_reward else (td_states, td_actions)
        mean = params["mean"][index]
        std = jnp.exp(jnp.maximum(params["log_std"][index], MIN_LOG_STD))
        kl = gaussian_kl_to_prior(mean, std, model.prior, model.prior_mean, model.prior_std)
        td = norm.logpdf(residual, mean, std)
        return -log_likelihood + jnp.sum(kl - config.td_weight * td)

    return loss


def initial_params(mdp: TabularMDP, model: ModelConfig) -> dict:
    """Q = 0 and q(R) = the prior's mean and sd (an untouched entry reports the prior)."""
    shape = model.reward_shape(mdp)
    return {
        "q": jnp.zeros((mdp.num_states, mdp.num_actions)),
        "mean": jnp.full(shape, model.prior_mean),
        "log_std": jnp.full(shape, math.log(model.prior_std)),
    }


def fit_tabular_avril(mdp: TabularMDP, demos: Demonstrations,
                      model: ModelConfig = ModelConfig(), config: AvrilConfig = AvrilConfig()):
    """Fit (MB-)AVRIL by full-batch Adam.

    Returns ``(params, losses [num_steps])``; ``params["mean"]`` and ``exp(params["log_std"])``
    are the variational posterior's mean and sd per reward entry.
    """
    loss_fn = avril_objective(mdp, demos, model, config)
    optimizer = optax.adam(config.learning_rate)

    @jax.jit
    def fit(params):
        def step(carry, _):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(loss_fn)(params)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, _), losses = jax.lax.scan(step, (params, optimizer.init(params)), None,
                                           length=config.num_steps)
        return params, losses

    params, losses = fit(initial_params(mdp, model))
    return jax.tree.map(np.asarray, params), np.asarray(losses)


def sample_avril(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig = ModelConfig(),
                 config: AvrilConfig = AvrilConfig(),
                 chains: ChainConfig = ChainConfig()) -> az.InferenceData:
    """Draws ``[chain, draw, ...]`` from the (MB-)AVRIL variational posterior, as InferenceData.

    ``chains`` gives the draws' shape (``num_chains`` x ``num_samples``) and ``seed``.
    ``posterior.attrs`` also hold ``variational_mean``, ``variational_std`` (JSON, the reward's
    shape) and ``final_loss``; ``sampling_time`` is the fitting time.
    """
    start = time.perf_counter()
    params, losses = fit_tabular_avril(mdp, demos, model, config)
    seconds = time.perf_counter() - start
    mean, std = params["mean"], np.exp(np.maximum(params["log_std"], MIN_LOG_STD))
    rng = np.random.default_rng(chains.seed)
    draws = mean + std * rng.standard_normal((chains.num_chains, chains.num_samples) + mean.shape)
    pairs = demonstrated_pairs(mdp.terminal, demos)
    per_pair = per_pair_of_q_draws(pairs, model.rationality, q_star_draws(mdp, draws))
    return tabular_inference_data(
        None, draws, None, None, method="mb-avril" if config.model_based else "avril",
        configs={"model": model, "avril": config, "chains": chains}, seed=chains.seed,
        setup_seconds=seconds,
        extra_attrs={
            "variational_mean": json.dumps(mean.tolist()),
            "variational_std": json.dumps(std.tolist()),
            "final_loss": float(losses[-1]),
        },
        likelihood=likelihood_groups(pairs, demos, per_pair),
    )
