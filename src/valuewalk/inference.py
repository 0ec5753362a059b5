"""The one place that runs NUTS: chains, adaptation, progress, checkpoints.

NUTS and its window adaptation (step size by dual averaging, diagonal or dense mass matrix) come
from BlackJAX. Chains are ``vmap``-ed (see ``_vmap_chains`` for why not ``pmap``).

Adapting on a guide density
---------------------------
``run_nuts`` can adapt on ``guide_logdensity_fn`` and then sample ``logdensity_fn`` with the
adapted step size and mass matrix. This is how the exact ValueWalk target is sampled. Its log
Jacobian is piecewise constant, so dual averaging on the exact target sees acceptance rates that
no step size fixes and shrinks the step size towards zero (every draw at the maximum tree depth).
The ValueWalk ``logdensity_fn`` returns the exact value but the gradient of the smooth guide
(``guide + stop_gradient(exact - guide)``), so the leapfrog integrator follows the guide's force
field while NUTS weighs every trajectory point by the exact density. This stays exact: leapfrog
with *any* position-dependent force is volume-preserving and reversible, and NUTS with such an
integrator and a fixed step size and mass matrix leaves the density it weighs with invariant.

Alternatively (``log_correction_fn``) NUTS moves on the guide alone and each move is accepted by
a Metropolis step on ``exact - guide``: one exact evaluation per draw instead of per leapfrog step,
but the acceptance falls as the state space grows (see ``benchmarks/RESULTS.md``).

Checkpoints and resume
----------------------
Draw ``i`` of every chain uses ``fold_in(sampling_key, i)``, so a run that is interrupted and
resumed from its checkpoint gives the same draws as one that was not.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.checkpoints import load_checkpoint, save_checkpoint
from valuewalk.errors import InputError

NUM_RECORDS = 8


@dataclass(frozen=True)
class SamplerConfig:
    """NUTS settings.

    Attributes
    ----------
    num_chains : independent chains, each with its own adaptation.
    num_warmup : adaptation iterations per chain (discarded).
    num_samples : kept draws per chain.
    seed : everything random derives from it.
    dense_mass : dense mass matrix (default diagonal: measured faster on the gridworlds).
    max_num_doublings : NUTS maximum tree depth (1023 leapfrog steps at 10).
    target_acceptance_rate : of the step-size adaptation.
    chunk_size : draws per compiled call; progress and checkpoints happen between chunks.
    progress : show progress bars.
    """

    num_chains: int = 4
    num_warmup: int = 1000
    num_samples: int = 1000
    seed: int = 0
    dense_mass: bool = False
    max_num_doublings: int = 10
    target_acceptance_rate: float = 0.8
    chunk_size: int = 100
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("num_chains", "num_samples", "chunk_size", "max_num_doublings"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name.replace('num_', '')} must be at least 1")
        if self.num_warmup < 0:
            raise InputError("warmup must be non-negative")
        if not 0 < self.target_acceptance_rate < 1:
            raise InputError("target acceptance rate must lie in (0, 1)")


class NUTSRun(NamedTuple):
    """Draws and diagnostics of a NUTS run.

    Attributes
    ----------
    positions : [C, N, D] draws of the flat position.
    stats : dict of [C, N] arrays: ``diverging``, ``tree_depth``, ``n_steps``,
        ``acceptance_rate``, ``energy``, ``lp`` (log density), ``step_size``.
    step_size : [C] adapted step sizes.
    inverse_mass_matrix : [C, D] or [C, D, D].
    warmup_seconds, sampling_seconds : wall time, compilation included.
    """

    positions: np.ndarray
    stats: dict
    step_size: np.ndarray
    inverse_mass_matrix: np.ndarray
    warmup_seconds: float
    sampling_seconds: float


def progress_bar(total: int, description: str, enabled: bool):
    """A tqdm bar of ``total`` steps, or None when disabled."""
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="it", leave=True)


def _vmap_chains(fn: Callable) -> Callable:
    """Compiled ``vmap`` over chains.

    Chains are not split across forced host devices with ``pmap``: on the 2-core machines this
    was measured on, a 144-state run under ``pmap`` sat at 6% CPU for 15 minutes (the devices
    starve each other of XLA's small CPU thread pool), while ``vmap`` finishes in about 4.
    """
    return jax.jit(jax.vmap(fn))


def run_nuts(
    logdensity_fn: Callable[[jax.Array], jax.Array],
    initial_positions: np.ndarray,
    config: SamplerConfig,
    guide_logdensity_fn: Callable[[jax.Array], jax.Array] | None = None,
    log_correction_fn: Callable[[jax.Array], jax.Array] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    fingerprint: str = "",
) -> NUTSRun:
    """Run ``config.num_chains`` NUTS chains on a flat position ``[D]``.

    Parameters
    ----------
    logdensity_fn : flat position [D] -> scalar log density to sample.
    initial_positions : [C, D] starting points.
    guide_logdensity_fn : optional smooth density used for warmup (see module docstring).
    log_correction_fn : optional flat position -> scalar, ``log target - log guide``. When given,
        NUTS moves on ``guide_logdensity_fn`` and every move is accepted with probability
        ``min(1, exp(correction(new) - correction(old)))``, so that the draws follow
        ``guide * exp(correction)`` exactly; ``logdensity_fn`` is then only used for ``lp``.
    checkpoint_path : optional ``.npz`` file written after every chunk of draws; when it exists
        and matches the configuration, sampling resumes from it (a larger ``num_samples`` than
        the checkpoint holds extends the chains; the draws equal those of one longer run).
    fingerprint : a string naming the target (data and model); a checkpoint written for another
        fingerprint is refused instead of resumed.
    """
    initial_positions = jnp.asarray(initial_positions, dtype=jnp.float64)
    num_chains, dimension = initial_positions.shape
    if num_chains != config.num_chains:
        raise InputError(f"expected {config.num_chains} initial positions, got {num_chains}")
    dense = bool(config.dense_mass)
    adapt_fn = guide_logdensity_fn or logdensity_fn
    warmup_key, sampling_key = jax.random.split(jax.random.key(config.seed))

    resumed = _load_checkpoint(checkpoint_path, config, dimension, fingerprint)
    start = time.perf_counter()
    if resumed is not None:
        step_size, inverse_mass_matrix = resumed["step_size"], resumed["inverse_mass_matrix"]
        positions = resumed["last_position"]
        warmup_seconds = float(resumed["warmup_seconds"])
    else:
        step_size, inverse_mass_matrix, positions = _warmup(
            adapt_fn, initial_positions, config, dense, warmup_key
        )
        warmup_seconds = time.perf_counter() - start

    kernel = blackjax.nuts.build_kernel()
    sample_fn = adapt_fn if log_correction_fn is not None else logdensity_fn
    correction = log_correction_fn or (lambda position: jnp.zeros(()))

    def init_one(position):
        return blackjax.nuts.init(position, sample_fn), correction(position)

    def chunk_one(carry, keys, chain_step_size, chain_imm):
        def one_step(carry, key):
            state, log_weight = carry
            nuts_key, accept_key = jax.random.split(key)
            proposal, info = kernel(
                nuts_key, state, sample_fn, chain_step_size, chain_imm, config.max_num_doublings
            )
            if log_correction_fn is None:
                state, accepted = proposal, jnp.ones((), bool)
            else:
                # Metropolis correction of a NUTS move on the smooth density (see module docs).
                proposal_weight = correction(proposal.position)
                log_ratio = proposal_weight - log_weight
                accepted = jnp.log(jax.random.uniform(accept_key)) < log_ratio
                state = jax.tree.map(lambda new, old: jnp.where(accepted, new, old), proposal, state)
                log_weight = jnp.where(accepted, proposal_weight, log_weight)
            record = (
                state.position,
                info.is_divergent,
                info.num_trajectory_expansions,
                info.num_integration_steps,
                info.acceptance_rate,
                info.energy,
                state.logdensity + log_weight,
                accepted,
            )
            return (state, log_weight), record

        return jax.lax.scan(one_step, carry, keys)

    init_chains = _vmap_chains(init_one)
    chunk_chains = _vmap_chains(chunk_one)

    sample_start = time.perf_counter()
    states = init_chains(jnp.asarray(positions))
    done = 0 if resumed is None else min(int(resumed["num_done"]), config.num_samples)
    recorded = [] if resumed is None else [
        tuple(resumed[f"record_{i}"][:, :done] for i in range(NUM_RECORDS))]
    chunk = min(config.chunk_size, config.num_samples)
    bar = progress_bar(config.num_samples, "sampling", config.progress)
    if bar is not None and done:
        bar.update(done)
    while done < config.num_samples:
        size = min(chunk, config.num_samples - done)
        # Keys for a whole chunk keep one compiled shape; draws past the end are dropped.
        draw_keys = jax.vmap(lambda i: jax.random.fold_in(sampling_key, i))(
            jnp.arange(done, done + chunk)
        )
        chain_keys = jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, num_chains))(draw_keys), 0, 1)
        new_states, record = chunk_chains(states, chain_keys, jnp.asarray(step_size), jnp.asarray(inverse_mass_matrix))
        record = tuple(np.asarray(r)[:, :size] for r in record)
        states = new_states
        recorded.append(record)
        done += size
        if bar is not None:
            bar.update(size)
        if checkpoint_path is not None:
            _save_checkpoint(
                checkpoint_path, config, dimension, fingerprint, recorded, done, step_size,
                inverse_mass_matrix, warmup_seconds,
            )
    if bar is not None:
        bar.close()
    sampling_seconds = time.perf_counter() - sample_start
    if resumed is not None:
        sampling_seconds += float(resumed["sampling_seconds"])
    columns = [np.concatenate([r[i] for r in recorded], axis=1) for i in range(NUM_RECORDS)]
    stats = {
        "diverging": columns[1].astype(bool),
        "tree_depth": columns[2].astype(np.int64),
        "n_steps": columns[3].astype(np.int64),
        "acceptance_rate": columns[4],
        "energy": columns[5],
        "lp": columns[6],
        "correction_accepted": columns[7].astype(bool),
        "step_size": np.broadcast_to(np.asarray(step_size)[:, None], columns[6].shape).copy(),
    }
    if checkpoint_path is not None:
        _save_checkpoint(
            checkpoint_path, config, dimension, fingerprint, recorded, done, step_size,
            inverse_mass_matrix, warmup_seconds, sampling_seconds,
        )
    return NUTSRun(
        positions=columns[0],
        stats=stats,
        step_size=np.asarray(step_size),
        inverse_mass_matrix=np.asarray(inverse_mass_matrix),
        warmup_seconds=warmup_seconds,
        sampling_seconds=sampling_seconds,
    )


def _warmup(adapt_fn, initial_positions, config: SamplerConfig, dense: bool, key):
    """Window adaptation per chain; returns step sizes [C], inverse mass matrices, positions [C, D]."""
    num_chains, dimension = initial_positions.shape
    if config.num_warmup == 0:
        imm = jnp.eye(dimension) if dense else jnp.ones(dimension)
        return (
            np.full(num_chains, 0.1),
            np.broadcast_to(imm, (num_chains,) + imm.shape).copy(),
            np.asarray(initial_positions),
        )
    adaptation = blackjax.window_adaptation(
        blackjax.nuts,
        adapt_fn,
        is_mass_matrix_diagonal=not dense,
        target_acceptance_rate=config.target_acceptance_rate,
        adaptation_info_fn=lambda state, info, adaptation_state: None,
        max_num_doublings=config.max_num_doublings,
    )

    def warm_one(chain_key, position):
        (state, parameters), _ = adaptation.run(chain_key, position, num_steps=config.num_warmup)
        return state.position, parameters["step_size"], parameters["inverse_mass_matrix"]

    bar = progress_bar(config.num_warmup, "warmup", config.progress)
    positions, step_size, imm = _vmap_chains(warm_one)(
        jax.random.split(key, num_chains), initial_positions
    )
    positions = np.asarray(positions)  # blocks until done
    if bar is not None:
        bar.update(config.num_warmup)
        bar.close()
    return np.asarray(step_size), np.asarray(imm), positions


def _checkpoint_key(config: SamplerConfig, dimension: int, fingerprint: str) -> str:
    """The target's fingerprint and the settings a resumed run must share with the first."""
    settings = (config.num_chains, config.num_warmup, config.seed, config.max_num_doublings,
                dimension)
    return f"{fingerprint}|{settings}"


def _save_checkpoint(path, config, dimension, fingerprint, recorded, done, step_size, imm,
                     warmup_seconds, sampling_seconds=0.0) -> None:
    columns = [np.concatenate([r[i] for r in recorded], axis=1) for i in range(NUM_RECORDS)]
    save_checkpoint(
        path,
        _checkpoint_key(config, dimension, fingerprint),
        num_done=done,
        step_size=np.asarray(step_size),
        inverse_mass_matrix=np.asarray(imm),
        last_position=columns[0][:, -1],
        warmup_seconds=warmup_seconds,
        sampling_seconds=sampling_seconds,
        **{f"record_{i}": c for i, c in enumerate(columns)},
    )


def _load_checkpoint(path, config, dimension, fingerprint):
    return load_checkpoint(path, _checkpoint_key(config, dimension, fingerprint))
