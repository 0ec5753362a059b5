"""Tabular ValueWalk from MDP and demonstrations to an InferenceData, in one call."""

from __future__ import annotations

import os
import time

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.checkpoints import fingerprint
from valuewalk.demos import Demonstrations
from valuewalk.errors import InputError
from valuewalk.inference import SamplerConfig, run_nuts
from valuewalk.mdp import TabularMDP
from valuewalk.priors import RewardLogPrior
from valuewalk.results import make_inference_data
from valuewalk.tabular.valuewalk import TargetConfig, build_target


def sample_posterior(
    mdp: TabularMDP,
    demos: Demonstrations,
    target_config: TargetConfig = TargetConfig(),
    sampler_config: SamplerConfig = SamplerConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    correction: str = "trajectory",
) -> az.InferenceData:
    """Sample the ValueWalk reward posterior.

    Returns an InferenceData whose ``posterior`` holds ``reward`` ``[chain, draw, state]`` (or
    ``[..., state, action]``) and the chain variable ``value`` ``[chain, draw, state]`` (or ``q``
    ``[chain, draw, state, action]``); ``sample_stats`` holds the NUTS statistics and
    ``posterior.attrs["sampling_time"]`` the seconds of the whole run, set-up and compilation
    included.

    ``correction`` says how the exact target's piecewise-constant Jacobian enters (see
    :mod:`valuewalk.inference`): ``"trajectory"`` (default) weights every point of every NUTS
    trajectory by the exact density; ``"draw"`` runs NUTS on the smooth guide and accepts each
    draw by a Metropolis step on the remainder (one determinant per draw, but the acceptance
    falls as the state space grows: 0.37 at 36 states, 0.25 at 144 in benchmarks/RESULTS.md).

    Example
    -------
    >>> from valuewalk.envs.gridworld import gridworld, boltzmann_demonstrations
    >>> mdp, reward = gridworld(3)
    >>> demos = boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    >>> posterior = sample_posterior(mdp, demos, TargetConfig(rationality=1.0))  # doctest: +SKIP
    >>> posterior.posterior["reward"].mean(("chain", "draw"))  # doctest: +SKIP
    """
    start = time.perf_counter()
    target = build_target(mdp, demos, target_config, log_prior=log_prior)
    shape = target.map_variable.shape
    dimension = int(np.prod(shape))

    def flat(fn):
        return lambda position: fn(position.reshape(shape))

    # Chains start around the MAP, dispersed by about one posterior sd in whitened coordinates.
    rng = np.random.default_rng(sampler_config.seed)
    center = np.asarray(target.position_fn(target.map_variable)).ravel()
    initial = center[None] + rng.normal(size=(sampler_config.num_chains, dimension))
    if correction not in ("trajectory", "draw"):
        raise InputError(f"correction must be trajectory or draw, got {correction!r}")
    per_draw_correction = target.log_correction_fn if correction == "draw" else None
    setup_seconds = time.perf_counter() - start
    run = run_nuts(
        flat(target.logdensity_fn),
        initial,
        sampler_config,
        guide_logdensity_fn=flat(target.guide_logdensity_fn),
        log_correction_fn=None if per_draw_correction is None else flat(per_draw_correction),
        checkpoint_path=checkpoint_path,
        fingerprint=fingerprint(mdp, demos, target_config, log_prior is None),
    )
    positions = jnp.asarray(run.positions).reshape(run.positions.shape[:2] + shape)
    per_draw = jax.jit(jax.vmap(jax.vmap(lambda z: (target.reward_fn(z), target.chain_variable_fn(z)))))
    rewards, variables = (np.asarray(x) for x in per_draw(positions))
    run = run._replace(warmup_seconds=run.warmup_seconds + setup_seconds)
    return make_inference_data(
        run,
        rewards,
        variables,
        "value" if target_config.reward_type == "state" else "q",
        {"target": target_config, "sampler": sampler_config},
        extra_attrs={"method": "valuewalk",
                     "reference_policy": target.reference_policy.tolist()},
    )

