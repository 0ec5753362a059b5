"""Tabular ValueWalk from MDP and demonstrations to an InferenceData, in one call."""

from __future__ import annotations

import os
import time

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.tabular.demos import Demonstrations
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.model import ModelConfig, fingerprint
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data
from valuewalk.tabular.valuewalk import ValueWalkConfig, build_target


def sample_posterior(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    valuewalk: ValueWalkConfig = ValueWalkConfig(),
    chains: ChainConfig = ChainConfig(),
    nuts: NUTSConfig = NUTSConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """Sample the ValueWalk reward posterior.

    Returns an InferenceData whose ``posterior`` holds ``reward`` ``[chain, draw, state]`` (or
    ``[..., state, action]``) and the chain variable ``value`` ``[chain, draw, state]`` (or ``q``
    ``[chain, draw, state, action]``); ``sample_stats`` holds the NUTS statistics and
    ``posterior.attrs["sampling_time"]`` the seconds of the whole run, set-up and compilation
    included.

    Example
    -------
    >>> import valuewalk as vw
    >>> vw.enable_x64()
    >>> mdp, reward = vw.gridworld(3)
    >>> demos = vw.boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    >>> model = vw.ModelConfig(rationality=1.0)
    >>> posterior = vw.sample_posterior(mdp, demos, model)  # doctest: +SKIP
    >>> posterior.posterior["reward"].mean(("chain", "draw"))  # doctest: +SKIP
    """
    require_x64()
    start = time.perf_counter()
    target = build_target(mdp, demos, model, valuewalk, log_prior=log_prior)
    shape = target.map_variable.shape
    dimension = int(np.prod(shape))

    def flat(fn):
        return lambda position: fn(position.reshape(shape))

    # Chains start around the MAP, dispersed by about one posterior sd in whitened coordinates.
    rng = np.random.default_rng(chains.seed)
    center = np.asarray(target.position_fn(target.map_variable)).ravel()
    initial = center[None] + rng.normal(size=(chains.num_chains, dimension))
    per_draw = valuewalk.correction == "draw" and target.log_correction_fn is not None
    kernel = build_kernel(
        "nuts", flat(target.logdensity_fn), nuts,
        guide_logdensity_fn=flat(target.guide_logdensity_fn),
        log_correction_fn=flat(target.log_correction_fn) if per_draw else None)
    def per_draw(fn):
        """``fn`` of a position, over ``[C, N, D]`` flat positions."""
        mapped = jax.jit(jax.vmap(jax.vmap(fn)))
        return lambda flat: np.asarray(mapped(jnp.asarray(flat).reshape(flat.shape[:2] + shape)))

    reward_of, chain_variable_of = per_draw(target.reward_fn), per_draw(target.chain_variable_fn)

    def rewards_of(draws):  # the quantities whose convergence counts
        return reward_of(draws["position"])

    setup_seconds = time.perf_counter() - start
    run = run_chains(kernel, initial, chains, checkpoint_path=checkpoint_path,
                     fingerprint=fingerprint(mdp, demos, model, log_prior, valuewalk),
                     monitor=rewards_of)
    return tabular_inference_data(
        run, run.monitored, chain_variable_of(run.draws["position"]),
        "value" if model.reward_type == "state" else "q",
        method="valuewalk", configs={"model": model, "valuewalk": valuewalk, "chains": chains,
                                     "nuts": nuts},
        seed=chains.seed, setup_seconds=setup_seconds,
        extra_attrs={"reference_policy": target.reference_policy.tolist()})
