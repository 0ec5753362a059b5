"""PolicyWalk (Ramachandran & Amir 2007): Metropolis random walk over rewards on a grid.

Each step changes one randomly chosen reward entry by ``+step`` or ``-step`` (``step`` = delta,
default 1 as in the authors' code), solves the MDP for Q*_R by policy iteration warm-started
from the current optimal policy, and accepts on prior x Boltzmann likelihood. The chain lives on
the lattice ``R_0 + delta Z^D``; its draws follow the exact posterior restricted to that lattice,
whose moments equal the continuous posterior's up to terms of order ``exp(-2 pi^2 sd^2 /
delta^2)`` (Poisson summation), negligible once the posterior sd exceeds delta.

Written to be fair to the baseline (as fast as we could make it):

* Policy evaluation is incremental. A chain carries ``M = (I - diag(c) P_pi)^-1``; a change of
  one reward entry moves the values by ``delta * M[:, s]`` (O(S)), so a proposal that keeps the
  optimal policy costs ``O(S A K)`` for its Q-values instead of a dense solve.
* Policy improvement switches one state at a time (the largest gain first) and updates ``M`` by
  Sherman-Morrison (``O(S^2)`` per switch); policy iteration with single switches converges to
  the same optimum.
* ``M``, the values and Q are recomputed from scratch (policy iteration with dense solves) at
  every kept draw, so round-off cannot accumulate over more than ``thin`` steps, and a resumed
  run repeats the uninterrupted one bit for bit.
* Steps are a compiled ``lax.scan``; chains are ``vmap``-ed on small MDPs and run one after
  the other on larger ones (see ``SEQUENTIAL_CHAINS_FROM_STATES``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.checkpoints import fingerprint, load_checkpoint, save_checkpoint
from valuewalk.demos import Demonstrations
from valuewalk.errors import InputError
from valuewalk.inference import progress_bar
from valuewalk.mdp import TabularMDP
from valuewalk.priors import RewardLogPrior
from valuewalk.results import make_inference_data
from valuewalk.tabular.bellman import SparseMDP, expected_next
from valuewalk.tabular.planning import (
    DenseMDP,
    expand_reward,
    improvable,
    policy_iteration,
    policy_matrix,
)
from valuewalk.tabular.reward_space import check_exact, log_posterior_fn, starting_reward
from valuewalk.tabular.valuewalk import TargetConfig

# Measured on the 2-core benchmark machine (us per chain-step): 9 states vmap 5, sequential 10;
# 144 states vmap 180, sequential 60 (vmap turns the branches into selects of S x S matrices).
SEQUENTIAL_CHAINS_FROM_STATES = 32
NUM_RECORDS = 5  # reward, Q*, policy, acceptance rate, policy switches per kept draw


@dataclass(frozen=True)
class PolicyWalkConfig:
    """PolicyWalk settings (per chain).

    Attributes
    ----------
    num_chains : independent chains.
    num_steps : Metropolis steps per chain after burn-in (paper: 1,000,000).
    thin : keep every ``thin``-th state (paper: 100), so ``num_steps // thin`` draws per chain.
    burn_in : steps per chain discarded first (rounded up to a multiple of
        ``thin * chunk_size``).
    step : the grid step delta of the proposal (paper: 1).
    proposal : ``grid`` (one entry moves by +-step, the original) or ``uniform`` (by
        ``step * U(-1, 1)``: the same exact posterior without the lattice, for tests that need
        continuous draws, such as Kolmogorov-Smirnov).
    seed : everything random derives from it.
    chunk_size : kept draws per compiled call; progress and checkpoints happen between chunks.
    progress : show a progress bar.
    """

    num_chains: int = 4
    num_steps: int = 1_000_000
    thin: int = 100
    burn_in: int = 10_000
    step: float = 1.0
    proposal: str = "grid"
    seed: int = 0
    chunk_size: int = 100
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("num_chains", "thin", "chunk_size"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name.replace('num_', '')} must be at least 1")
        if self.num_steps < self.thin:
            raise InputError(f"steps ({self.num_steps}) must be at least thin ({self.thin})")
        if self.burn_in < 0:
            raise InputError("burn-in must be non-negative")
        if self.proposal not in ("grid", "uniform"):
            raise InputError(f"proposal must be grid or uniform, got {self.proposal!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise InputError(f"step must be positive and finite, got {self.step}")

    @property
    def num_draws(self) -> int:
        return self.num_steps // self.thin

    @property
    def num_burn_in_draws(self) -> int:
        return -(-self.burn_in // self.thin)


class ChainState(NamedTuple):
    """One PolicyWalk chain: the reward and everything derived from it.

    reward [S] or [S, A]; policy int [S] (optimal for the reward); inverse [S, S] =
    (I - diag(c) P_policy)^-1; values [S] = V*; q_values [S, A] = Q*; logdensity scalar.
    """

    reward: jax.Array
    policy: jax.Array
    inverse: jax.Array
    values: jax.Array
    q_values: jax.Array
    logdensity: jax.Array


def build_chain(mdp: TabularMDP, log_posterior, reward_shape, config: PolicyWalkConfig):
    """``(refresh, run_block)``: pure functions of one chain (to be ``vmap``-ed).

    ``refresh(reward, policy) -> ChainState`` solves the MDP from scratch (warm-started at
    ``policy``); ``run_block(state, keys [thin]) -> (state, (accepted, switches))`` runs ``thin``
    Metropolis steps.
    """
    dense = DenseMDP.from_mdp(mdp)
    sparse = SparseMDP.from_mdp(mdp)
    num_states, num_actions = mdp.num_states, mdp.num_actions
    states = jnp.arange(num_states)
    dimension = int(np.prod(reward_shape))
    state_reward = len(reward_shape) == 1

    def refresh(reward, policy):
        reward_sa = expand_reward(reward, num_actions)
        q_values, policy = policy_iteration(dense, reward_sa, policy)
        inverse = jnp.linalg.inv(policy_matrix(dense, policy))
        values = q_values[states, policy]
        return ChainState(reward, policy, inverse, values, q_values,
                          log_posterior(reward, q_values))

    def improve(reward_sa, policy, inverse, values, q_values):
        """Policy iteration by single switches with Sherman-Morrison updates of ``inverse``."""

        def cond(carry):
            policy, _, _, q_values, switches = carry
            return jnp.any(improvable(q_values, policy)) & (switches < 10 * num_states * num_actions)

        def body(carry):
            policy, inverse, values, q_values, switches = carry
            gain = jnp.where(improvable(q_values, policy),
                             q_values.max(axis=-1) - q_values[states, policy], -jnp.inf)
            s = jnp.argmax(gain)
            new_action = jnp.argmax(q_values[s]).astype(policy.dtype)
            # Row s of (I - diag(c) P_pi) changes by -u^T.
            u = dense.continuation[s] * (dense.transitions[s, new_action]
                                         - dense.transitions[s, policy[s]])
            u_inverse = u @ inverse
            inverse = inverse + jnp.outer(inverse[:, s], u_inverse) / (1.0 - u_inverse[s])
            policy = policy.at[s].set(new_action)
            values = inverse @ reward_sa[states, policy]
            q_values = reward_sa + sparse.continuation[:, None] * expected_next(sparse, values)
            return policy, inverse, values, q_values, switches + 1

        return jax.lax.while_loop(cond, body, (policy, inverse, values, q_values, 0))

    def metropolis_step(state: ChainState, key):
        index_key, sign_key, accept_key = jax.random.split(key, 3)
        index = jax.random.randint(index_key, (), 0, dimension)
        if config.proposal == "grid":
            delta = jnp.where(jax.random.bernoulli(sign_key), config.step, -config.step)
        else:
            delta = config.step * jax.random.uniform(sign_key, minval=-1.0, maxval=1.0)
        reward = state.reward.ravel().at[index].add(delta).reshape(reward_shape)
        reward_sa = expand_reward(reward, num_actions)
        if state_reward:
            s, policy_delta = index, delta
        else:
            s = index // num_actions
            policy_delta = jnp.where(state.policy[s] == index % num_actions, delta, 0.0)
        values = state.values + policy_delta * state.inverse[:, s]
        q_values = reward_sa + sparse.continuation[:, None] * expected_next(sparse, values)
        policy, inverse, values, q_values, switches = improve(
            reward_sa, state.policy, state.inverse, values, q_values)
        proposal = ChainState(reward, policy, inverse, values, q_values,
                              log_posterior(reward, q_values))
        accepted = jnp.log(jax.random.uniform(accept_key)) < proposal.logdensity - state.logdensity
        state = jax.lax.cond(accepted, lambda: proposal, lambda: state)
        return state, (accepted, switches)

    def run_block(state, keys):
        state, (accepted, switches) = jax.lax.scan(metropolis_step, state, keys)
        return state, (accepted.mean(), switches.sum())

    return refresh, run_block


def sample_policywalk(
    mdp: TabularMDP,
    demos: Demonstrations,
    target_config: TargetConfig = TargetConfig(),
    config: PolicyWalkConfig = PolicyWalkConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """PolicyWalk draws of the exact reward posterior, as an InferenceData.

    ``posterior`` holds ``reward`` ``[chain, draw, state(, action)]`` and ``q`` (Q*_R)
    ``[chain, draw, state, action]``; ``sample_stats`` the acceptance rate and the number of
    policy switches over each thinning block.
    """
    check_exact(target_config, "PolicyWalk")
    start = time.perf_counter()
    log_posterior = log_posterior_fn(mdp, demos, target_config, log_prior)
    reward_shape = ((mdp.num_states,) if target_config.reward_type == "state"
                    else (mdp.num_states, mdp.num_actions))
    refresh, run_block = build_chain(mdp, log_posterior, reward_shape, config)

    def one_draw(state, keys):  # keys [thin]
        state = refresh(state.reward, state.policy)
        state, stats = run_block(state, keys)
        return state, (state.reward, state.q_values, state.policy) + stats

    def chunk_one(state, keys):  # keys [chunk, thin]
        return jax.lax.scan(one_draw, state, keys)

    init_chains = jax.jit(jax.vmap(refresh))
    if mdp.num_states >= SEQUENTIAL_CHAINS_FROM_STATES:
        # One chain after the other: unbatched, the policy-improvement loop and the
        # accept/reject branch only do work for the chain that needs it.
        chunk_chains = jax.jit(lambda states, keys: jax.lax.map(lambda args: chunk_one(*args),
                                                                (states, keys)))
    else:
        chunk_chains = jax.jit(jax.vmap(chunk_one))
    num_chains = config.num_chains
    burn_key, sampling_key = jax.random.split(jax.random.key(config.seed))

    def block_keys(base_key, first, count):
        """[C, count, thin] keys of draws first .. first + count - 1 (one key per draw index)."""
        draw_keys = jax.vmap(lambda i: jax.random.fold_in(base_key, i))(
            jnp.arange(first, first + count))
        keys = jax.vmap(lambda k: jax.random.split(k, num_chains * config.thin))(draw_keys)
        return jnp.swapaxes(keys.reshape(count, num_chains, config.thin), 0, 1)

    run_fingerprint = fingerprint(mdp, demos, target_config, log_prior is None,
                                  (config.num_chains, config.thin, config.burn_in, config.step,
                                   config.proposal, config.seed))
    resumed = load_checkpoint(checkpoint_path, run_fingerprint)
    chunk = min(config.chunk_size, config.num_draws)
    if resumed is None:
        reward0, policy0 = starting_reward(mdp, demos, target_config, log_prior)
        rng = np.random.default_rng(config.seed)
        # Chains start on lattices around the MAP, dispersed by a few grid steps.
        rewards = reward0[None] + config.step * rng.normal(size=(num_chains,) + reward0.shape) * 3
        states = init_chains(jnp.asarray(rewards), jnp.tile(jnp.asarray(policy0), (num_chains, 1)))
        for first in range(0, config.num_burn_in_draws, chunk):
            states, _ = chunk_chains(states, block_keys(burn_key, first, chunk))
        done, recorded, previous_seconds = 0, [], 0.0
    else:
        states = init_chains(jnp.asarray(resumed["last_reward"]),
                             jnp.asarray(resumed["last_policy"]))
        done = min(int(resumed["num_done"]), config.num_draws)
        recorded = [tuple(resumed[f"record_{i}"][:, :done] for i in range(NUM_RECORDS))]
        previous_seconds = float(resumed["seconds"])
    warmup_seconds = time.perf_counter() - start

    bar = progress_bar(config.num_draws, "PolicyWalk draws", config.progress)
    if bar is not None and done:
        bar.update(done)
    sample_start = time.perf_counter()
    while done < config.num_draws:
        size = min(chunk, config.num_draws - done)
        states, record = chunk_chains(states, block_keys(sampling_key, done, chunk))
        recorded.append(tuple(np.asarray(r)[:, :size] for r in record))
        done += size
        if bar is not None:
            bar.update(size)
        if checkpoint_path is not None:
            columns = [np.concatenate([r[i] for r in recorded], axis=1)
                       for i in range(NUM_RECORDS)]
            save_checkpoint(
                checkpoint_path, run_fingerprint, num_done=done,
                last_reward=columns[0][:, -1],
                last_policy=columns[2][:, -1],
                seconds=previous_seconds + warmup_seconds + time.perf_counter() - sample_start,
                **{f"record_{i}": c for i, c in enumerate(columns)},
            )
    if bar is not None:
        bar.close()
    sampling_seconds = time.perf_counter() - sample_start + previous_seconds
    rewards, q_values, _, acceptance, switches = (
        np.concatenate([r[i] for r in recorded], axis=1) for i in range(NUM_RECORDS))
    run = _Run(
        stats={"acceptance_rate": acceptance, "policy_switches": switches.astype(np.int64)},
        warmup_seconds=warmup_seconds if resumed is None else 0.0,
        sampling_seconds=sampling_seconds,
    )
    return make_inference_data(
        run, rewards, q_values, "q",
        {"target": target_config, "policywalk": config},
        extra_attrs={"method": "policywalk"},
    )


class _Run(NamedTuple):
    stats: dict
    warmup_seconds: float
    sampling_seconds: float
