"""The one driver: runs any :class:`~valuewalk.core.kernels.Kernel` over chains.

Warmup (the kernel's own, or discarded steps) with a live progress bar, then draws in chunks:
each chunk is one compiled ``lax.scan`` over the chains (``vmap``, or one after another for
kernels that ask for it), with progress and a checkpoint between chunks. What a kernel reports
is recorded by name: ``position`` and every field of its Info.

Random keys
-----------
``warmup_key, sampling_key = split(key(seed))``. Chain ``c`` warms up with
``split(warmup_key, C)[c]`` (a kernel without warmup: discarded step ``i`` uses
``split(fold_in(warmup_key, i), C)[c]``), and draw ``i`` of chain ``c`` uses
``split(fold_in(sampling_key, i), C)[c]``. The draws therefore do not depend on the chunk size,
and a run that is interrupted and resumed from its checkpoint gives the same draws as one that
was not.

Checkpoints
-----------
Written after every chunk (atomically), of a tuning warmup too: the chains' states, the tuned
parameters and the records so far (in the warmup: the tuning states), under a key that digests
the target's fingerprint, the kernel's name and settings, and every driver setting that changes
the draws. A checkpoint with another key is
refused with one line; a second run on a checkpoint that a live run holds is refused (a lock).
A larger ``num_samples`` than the checkpoint holds extends the chains.

Chains are ``vmap``-ed (or mapped one after another) on one device; those mapped one after
another are split evenly over the local devices where there are several
(:mod:`valuewalk.core.devices`, which says why and when vmapped ones are; the ``valuewalk``
command makes one CPU device per usable core). A chain's draws are the same, to rounding, on
any split.
"""

from __future__ import annotations

import functools
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.checkpoints import digest, held_lock, load_checkpoint, save_checkpoint
from valuewalk.core.devices import chain_devices
from valuewalk.core.errors import InputError, ValueWalkWarning
from valuewalk.core.kernels import Kernel
from valuewalk.core.options import option


@dataclass(frozen=True)
class ChainConfig:
    """How many chains and draws, and how the run is driven.

    Attributes
    ----------
    num_chains : independent chains, each with its own warmup.
    num_warmup : warmup iterations per chain (discarded).
    num_samples : kept draws per chain.
    seed : everything random derives from it.
    chunk_size : draws per compiled call, at most; progress and checkpoints happen between
        chunks (the draws do not depend on it).
    progress : show progress bars.
    target_ess : when set, ``num_samples`` is a minimum: the chains keep drawing, a chunk at a
        time, until the monitored quantities (the rewards) reach a minimum bulk ESS of
        ``target_ess`` and a maximum rank-normalised split R-hat of ``max_rhat``, or until
        ``max_minutes`` have passed.
    max_rhat : the R-hat bound of that rule.
    max_minutes : wall-time budget of the run, warmup included, over all its invocations: a
        resumed run has what its checkpoint leaves of it (the checkpointed seconds of the
        earlier invocations; the chunk an interruption cut short is neither kept nor counted).
        At the budget the run stops with what it has (one chunk at least, unless a resumed run
        has its draws already), even short of ``num_samples``, and reports whether it
        converged. Once a chunk's time is known, the next is cut to the draws that fit in what
        is left of the budget at that rate, so a run overshoots its budget by about one draw's
        time, not one chunk's. (With or without
        a budget, the first chunk of the warmup and of the draws is a tenth of a chunk, 10
        draws at least, to measure that rate, and later chunks are cut to about two minutes'
        work, so that progress and checkpoints keep coming on slow targets.) A warmup the
        budget ends early keeps the parameters tuned so far (with a warning); a kernel's
        one-call warmup (MAMS, MCLMC) is not cut.
    """

    num_chains: int = option(4, "number of chains", flag="--chains")
    num_warmup: int = option(1000, "warmup iterations per chain", flag="--warmup")
    num_samples: int = option(1000, "kept draws per chain", flag="--samples")
    seed: int = option(0, "random seed")
    chunk_size: int = option(100, "draws per compiled call", cli=False)
    progress: bool = option(True, "hide progress bars", flag="--no-progress")
    target_ess: float | None = option(
        None, "keep drawing past --samples until the min bulk ESS of the rewards reaches this "
        "and their max R-hat is at most --max-rhat (default: a fixed number of draws)")
    max_rhat: float = option(1.01, "the R-hat bound of --target-ess")
    max_minutes: float | None = option(
        None, "wall-time budget of the run in minutes, over all its invocations (a resumed run "
        "has what is left); at the budget it stops with what it has (default: none)")

    def __post_init__(self) -> None:
        for name, label in (("num_chains", "chains"), ("num_samples", "samples"),
                            ("chunk_size", "chunk size")):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{label} must be at least 1")
        if self.num_warmup < 0:
            raise InputError("warmup must be non-negative")
        for name, value in (("target ESS", self.target_ess), ("max minutes", self.max_minutes)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be positive, got {value}")
        if not (math.isfinite(self.max_rhat) and self.max_rhat > 1):
            raise InputError(f"max R-hat must be above 1, got {self.max_rhat}")


class ChainRun(NamedTuple):
    """Draws and what the kernel reported.

    Attributes
    ----------
    draws : name -> [C, N, ...]: ``position`` and every field of the kernel's Info.
    parameters : the kernel's tuned parameters, a pytree of [C, ...] arrays.
    warmup_seconds, sampling_seconds : wall time, compilation included (summed over resumes).
    convergence : :class:`Convergence` of the monitored quantities over all draws.
    monitored : the monitor's output on all draws, ``[C, N, ...]`` (callers reuse it rather
        than computing it again).
    num_devices : the devices the chains were split over (:func:`valuewalk.core.devices.
        chain_devices`).
    warmup_done : warmup iterations run, ``num_warmup`` unless the time budget ended the
        warmup early.
    resumed_seconds : the part of ``warmup_seconds + sampling_seconds`` spent by earlier
        invocations, whose checkpoint this one resumed (0 for a run from the start).
    """

    draws: dict[str, np.ndarray]
    parameters: Any
    warmup_seconds: float
    sampling_seconds: float
    convergence: Convergence | None = None
    monitored: np.ndarray | None = None
    num_devices: int = 1
    warmup_done: int = 0
    resumed_seconds: float = 0.0


class Convergence(NamedTuple):
    """Max rank-normalised split R-hat and min bulk ESS of the monitored quantities, and
    whether they meet the config's rule: ESS at least ``target_ess`` (when unset, 100 per
    chain) and R-hat at most ``max_rhat`` (not checked for one chain). Chains that sit in
    different modes give a large R-hat, so they are reported as not converged."""

    max_rhat: float
    min_ess: float
    converged: bool


def progress_bar(total: int, description: str, enabled: bool):
    """A tqdm bar of ``total`` steps, or None when disabled."""
    if not enabled or total <= 0:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="it", leave=True)


def checkpoint_key(kernel: Kernel, config: ChainConfig, shape: tuple, fingerprint: str) -> str:
    """Digest of everything a resumed run must share with the first (not the sample count)."""
    return digest(fingerprint, kernel.name, sorted(kernel.settings.items()), config.num_chains,
                  config.num_warmup, config.seed, tuple(shape))


Monitor = Callable[[dict[str, np.ndarray]], np.ndarray]


def run_chains(
    kernel: Kernel,
    initial_positions: np.ndarray,
    config: ChainConfig,
    checkpoint_path: str | os.PathLike | None = None,
    fingerprint: str = "",
    monitor: Monitor | None = None,
    split_vmapped_chains: bool = False,
) -> ChainRun:
    """Run ``config.num_chains`` chains of ``kernel`` from ``initial_positions [C, ...]``.

    ``fingerprint`` names the target (data and model): a checkpoint written for another
    fingerprint, kernel setting or driver setting is refused instead of resumed.
    ``monitor(draws) -> [C, N, ...]`` gives the quantities whose convergence counts (e.g. the
    rewards of every draw; default: the positions); with ``config.target_ess`` set the run
    draws until they converge (see :class:`ChainConfig`). It must act on each draw alone: the
    driver applies it to each chunk of draws once, as the chunk comes, and joins the results.
    ``split_vmapped_chains``: split vmapped chains over the local devices too (see
    :func:`valuewalk.core.devices.chain_devices`; chains mapped one after another always are).
    """
    initial_positions = jnp.asarray(initial_positions)
    if initial_positions.shape[0] != config.num_chains:
        raise InputError(f"expected {config.num_chains} initial positions, got "
                         f"{initial_positions.shape[0]}")
    key = checkpoint_key(kernel, config, initial_positions.shape, fingerprint)
    monitor = monitor or (lambda draws: draws["position"])
    if checkpoint_path is None:
        return _run(kernel, initial_positions, config, None, key, monitor,
                    split_vmapped_chains)
    with held_lock(checkpoint_path):
        return _run(kernel, initial_positions, config, checkpoint_path, key, monitor,
                    split_vmapped_chains)


def convergence_of(values: np.ndarray, config: ChainConfig) -> Convergence:
    """R-hat and ESS of ``values [C, N, ...]`` against the config's rule."""
    from valuewalk.core.diagnostics import ESS_PER_CHAIN_LIMIT, max_rhat_and_min_ess

    rhat, ess = max_rhat_and_min_ess(values)
    target = config.target_ess or ESS_PER_CHAIN_LIMIT * config.num_chains
    single_chain = values.shape[0] == 1
    converged = bool(np.isfinite(ess) and ess >= target
                     and (single_chain or (np.isfinite(rhat) and rhat <= config.max_rhat)))
    return Convergence(float(rhat), float(ess), converged)


def _map_chains(kernel: Kernel, fn: Callable, shared: int = 0,
                devices: list | None = None) -> Callable:
    """``fn`` over the chains: the leading axis of every argument but the last ``shared``,
    which all chains share. With several ``devices`` the chains are split evenly over them
    (``shard_map``; :mod:`valuewalk.core.devices`), each device mapping its own."""

    def on_one_device(*args):
        split = len(args) - shared
        per_chain, common = args[:split], args[split:]
        if kernel.chain_map == "sequential":
            return jax.lax.map(lambda xs: fn(*xs, *common), per_chain)
        return jax.vmap(fn, in_axes=(0,) * split + (None,) * shared)(*args)

    if devices is None or len(devices) == 1:
        return jax.jit(on_one_device)
    mesh = jax.sharding.Mesh(np.asarray(devices), ("chains",))
    chains, common = jax.sharding.PartitionSpec("chains"), jax.sharding.PartitionSpec()

    def mapped(*args):
        specs = (chains,) * (len(args) - shared) + (common,) * shared
        return jax.shard_map(on_one_device, mesh=mesh, in_specs=specs, out_specs=chains,
                             check_vma=False)(*args)

    return jax.jit(mapped)


RATE_PROBE_FRACTION = 10  # the first chunk is this fraction of a full one
MIN_CHUNK = 10  # ... but no fewer draws than this (or the chunk, where smaller)
CHUNK_SECONDS = 120.0  # once the rate is known, a chunk is cut to about this much work


def _next_chunk_size(size: int, seconds_per_draw: float | None, deadline: float) -> int:
    """``size`` cut to about ``CHUNK_SECONDS`` of work at ``seconds_per_draw`` (the last
    chunk's rate), so that progress, checkpoints and convergence checks come at least that
    often however slow a draw is, and to the draws that fit before ``deadline``; one at least.
    While no rate is known, a tenth of ``size`` (``MIN_CHUNK`` at least) measures it, so a slow
    first chunk cannot overrun a budget, or go without progress, for a whole chunk."""
    if seconds_per_draw is None:
        return min(size, max(MIN_CHUNK, size // RATE_PROBE_FRACTION))
    seconds_per_draw = max(seconds_per_draw, 1e-9)
    size = min(size, max(1, int(CHUNK_SECONDS / seconds_per_draw)))
    if math.isfinite(deadline):
        size = min(size, max(1, int((deadline - time.perf_counter()) / seconds_per_draw)))
    return size


def _chain_keys(base_key, first: int, count: int, num_chains: int):
    """[C, count] keys of draws first .. first + count - 1 (one key per draw index)."""
    draw_keys = jax.vmap(lambda i: jax.random.fold_in(base_key, i))(
        jnp.arange(first, first + count))
    return jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, num_chains))(draw_keys), 0, 1)


def _run(kernel: Kernel, initial_positions, config: ChainConfig, checkpoint_path, key,
         monitor: Monitor, split_vmapped_chains: bool = False) -> ChainRun:
    num_chains = config.num_chains
    warmup_key, sampling_key = jax.random.split(jax.random.key(config.seed))
    init_keys = jax.random.split(jax.random.fold_in(warmup_key, 1), num_chains)
    devices = chain_devices(num_chains, kernel.chain_map, split_vmapped_chains)
    init_chains_with_keys = _map_chains(kernel, kernel.init, devices=devices)

    def init_chains(positions):
        return init_chains_with_keys(positions, init_keys)

    def chunk_one(state, keys, parameters, active):
        """``len(keys)`` steps of one chain; steps where ``active`` (shared by the chains, so
        a real branch under ``vmap``) is False are skipped: they cost nothing and leave the
        state as it is."""

        def one(state, inputs):
            step_key, is_active = inputs
            skipped_info = jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype),
                                        jax.eval_shape(kernel.step, step_key, state,
                                                       parameters)[1])
            state, info = jax.lax.cond(is_active,
                                       lambda s: kernel.step(step_key, s, parameters),
                                       lambda s: (s, skipped_info), state)
            return state, (kernel.position(state), info)

        return jax.lax.scan(one, state, (keys, active))

    chunk_chains = _map_chains(kernel, chunk_one, shared=1, devices=devices)
    chunk = min(config.chunk_size, config.num_samples)

    def run_chunk(states, base_key, first, size, parameters):
        # Keys for a whole chunk keep one compiled shape; steps past ``size`` are skipped.
        keys = _chain_keys(base_key, first, chunk, num_chains)
        return chunk_chains(states, keys, parameters, jnp.arange(chunk) < size)

    resumed = load_checkpoint(checkpoint_path, key)
    start = time.perf_counter()
    resumed_seconds = _checkpointed_seconds(resumed)
    # The budget is the run's, over all its invocations: a resumed run has what the earlier
    # ones left of it.
    deadline = math.inf if config.max_minutes is None else (
        start + 60 * config.max_minutes - resumed_seconds)
    if resumed is not None and str(resumed.get("phase", "sampling")) == "sampling":
        states = _unflatten(jax.eval_shape(init_chains, initial_positions), resumed, "state")
        parameters = _unflatten(_default_parameters(kernel, initial_positions), resumed,
                                "parameter")
        warmup_seconds = float(resumed["warmup_seconds"])
        previous_seconds = float(resumed["sampling_seconds"])
        # checkpoints written before warmup_done was recorded come from whole warmups
        warmup_done = int(resumed.get("warmup_done", config.num_warmup))
        done = int(resumed["num_done"])
        if config.target_ess is None:
            done = min(done, config.num_samples)
        recorded = [{str(name): resumed[f"record_{name}"][:, :done]
                     for name in resumed["record_names"]}]
        monitored = [np.asarray(monitor(recorded[0]))]
    else:
        def save_tuning(tuning_states, warmup_done, seconds):
            if checkpoint_path is not None:
                save_checkpoint(checkpoint_path, key, phase=np.array("warmup"),
                                warmup_done=warmup_done, warmup_seconds=seconds,
                                **_leaves("tuning", tuning_states))

        states, parameters, warmup_seconds, warmup_done = _warmup(
            kernel, initial_positions, config, warmup_key, init_chains, run_chunk, chunk,
            deadline, resumed, save_tuning, devices)
        previous_seconds, done, recorded, monitored = 0.0, 0, [], []

    sample_start = time.perf_counter()
    bar = progress_bar(config.num_samples, "sampling", config.progress)
    if bar is not None and done:
        bar.update(done)

    def finished() -> bool:
        if done < config.num_samples:
            return False
        if config.target_ess is None:
            return True
        current = convergence_of(np.concatenate(monitored, axis=1), config)
        if bar is not None:
            bar.set_postfix_str(f"R-hat {current.max_rhat:.3f}, ESS {current.min_ess:.0f}")
        return current.converged

    seconds_per_draw = None
    while not finished() and (time.perf_counter() < deadline or not recorded):
        size = chunk if done >= config.num_samples else min(chunk, config.num_samples - done)
        size = _next_chunk_size(size, seconds_per_draw, deadline)
        if bar is not None and done + size > bar.total:
            bar.total = done + size
        chunk_start = time.perf_counter()
        states, (positions, info) = run_chunk(states, sampling_key, done, size, parameters)
        jax.block_until_ready(positions)
        seconds_per_draw = (time.perf_counter() - chunk_start) / size
        record = {"position": positions, **info._asdict()}
        recorded.append({name: np.asarray(value)[:, :size] for name, value in record.items()})
        monitored.append(np.asarray(monitor(recorded[-1])))
        done += size
        if bar is not None:
            bar.update(size)
        if checkpoint_path is not None:
            _save(checkpoint_path, key, states, parameters, recorded, done, warmup_seconds,
                  previous_seconds + time.perf_counter() - sample_start, warmup_done)
    if bar is not None:
        bar.close()
    sampling_seconds = previous_seconds + time.perf_counter() - sample_start
    draws = _concatenate(recorded)
    if checkpoint_path is not None:
        _save(checkpoint_path, key, states, parameters, recorded, done, warmup_seconds,
              sampling_seconds, warmup_done)
    monitored = np.concatenate(monitored, axis=1)
    return ChainRun(draws, jax.tree.map(np.asarray, parameters), warmup_seconds,
                    sampling_seconds, convergence_of(monitored, config), monitored, len(devices),
                    warmup_done, resumed_seconds)


def _checkpointed_seconds(resumed: dict | None) -> float:
    """Sampler seconds (warmup and draws) that the invocations before this one spent, as
    their last checkpoint recorded them (0 without a checkpoint)."""
    if resumed is None:
        return 0.0
    sampling = resumed["sampling_seconds"] if "sampling_seconds" in resumed else 0.0
    return float(resumed["warmup_seconds"]) + float(sampling)


def _default_parameters(kernel: Kernel, initial_positions):
    return jax.vmap(kernel.default_parameters)(initial_positions)


def _warmup(kernel, initial_positions, config, warmup_key, init_chains, run_chunk, chunk,
            deadline=math.inf, resumed=None, save_tuning=None, devices=None):
    """(states, parameters, seconds, iterations run) after ``config.num_warmup`` iterations
    per chain, or fewer where ``deadline`` ends the warmup.

    A :class:`~valuewalk.core.kernels.Tuning` warmup runs a chunk of iterations per compiled
    call (``config.chunk_size`` at most), calls ``save_tuning(tuning_states, iterations_done,
    seconds)`` after each (``resumed``, a checkpoint in its warmup phase, continues from
    there), and stops early (after one chunk at least) at ``deadline``, with the parameters
    tuned so far. A kernel without a tuning warmup runs its discarded steps a chunk at a time
    and stops early in the same way; a one-call warmup (``Kernel.warmup``) runs to its end.
    """
    num_chains, num_warmup = config.num_chains, config.num_warmup
    parameters = _default_parameters(kernel, initial_positions)
    start = time.perf_counter()
    if num_warmup == 0:
        return init_chains(initial_positions), parameters, 0.0, 0
    bar = progress_bar(num_warmup, "warmup", config.progress)
    iterations_done = num_warmup  # chunks() lowers it where the budget ends the warmup

    def chunks(size, first=0):
        """Yield (first, size) of each chunk until the warmup or the budget ends."""
        nonlocal iterations_done
        seconds_per_step = None
        while first < num_warmup:
            if first and time.perf_counter() >= deadline:
                iterations_done = first
                warnings.warn(f"the time budget ended the warmup after {first} of "
                              f"{num_warmup} iterations", ValueWalkWarning, stacklevel=3)
                return
            step_count = _next_chunk_size(min(size, num_warmup - first), seconds_per_step,
                                          deadline)
            chunk_start = time.perf_counter()
            yield first, step_count
            seconds_per_step = (time.perf_counter() - chunk_start) / step_count
            first += step_count
            if bar is not None:
                bar.update(step_count)

    if kernel.tuning is not None:
        tuning, chunk = kernel.tuning(num_warmup), min(config.chunk_size, num_warmup)
        tuning_init = _map_chains(kernel, tuning.init, devices=devices)
        tuning_chunk = _map_chains(kernel, functools.partial(_tuning_chunk, tuning), shared=2,
                                   devices=devices)
        # chain c's iteration i uses split(split(warmup_key, C)[c], num_warmup)[i], as
        # blackjax.window_adaptation does
        keys = jax.vmap(lambda k: jax.random.split(k, num_warmup))(
            jax.random.split(warmup_key, num_chains))
        previous_seconds, resumed_at = 0.0, 0
        if resumed is None:
            tuning_states = tuning_init(initial_positions)
        else:
            tuning_states = _unflatten(jax.eval_shape(tuning_init, initial_positions), resumed,
                                       "tuning")
            resumed_at = int(resumed["warmup_done"])
            previous_seconds = float(resumed["warmup_seconds"])
            if bar is not None:
                bar.update(resumed_at)
        for first, step_count in chunks(chunk, resumed_at):
            # one compiled shape: iterations past step_count are skipped
            indices = jnp.minimum(first + jnp.arange(chunk), num_warmup - 1)
            tuning_states = jax.block_until_ready(tuning_chunk(
                tuning_states, keys[:, indices], indices, jnp.arange(chunk) < step_count))
            if save_tuning is not None:
                save_tuning(tuning_states, first + step_count,
                            previous_seconds + time.perf_counter() - start)
        positions, parameters = _map_chains(kernel, tuning.final, devices=devices)(
            tuning_states)
        states = init_chains(jnp.asarray(np.asarray(positions)))
        if bar is not None:
            bar.close()
        return (states, parameters, previous_seconds + time.perf_counter() - start,
                iterations_done)
    if kernel.warmup is not None:
        # no progress bar, no host callback in the compiled warmup
        tick = None if bar is None else (lambda: bar.update(1))
        warm = _map_chains(kernel, lambda rng_key, position: kernel.warmup(
            rng_key, position, num_warmup, tick), devices=devices)
        positions, parameters = warm(jax.random.split(warmup_key, num_chains), initial_positions)
        states = init_chains(jnp.asarray(np.asarray(positions)))
    else:
        states = init_chains(initial_positions)
        for first, step_count in chunks(chunk):
            states, _ = jax.block_until_ready(run_chunk(states, warmup_key, first, step_count,
                                                        parameters))
    if bar is not None:
        bar.close()
    return states, parameters, time.perf_counter() - start, iterations_done


def _tuning_chunk(tuning, state, keys, indices, active):
    """Tuning iterations ``indices`` of one chain (``keys`` [n], ``indices`` [n], ``active``
    [n] shared by the chains: inactive iterations are skipped and leave the state as it is)."""

    def one(state, inputs):
        step_key, index, is_active = inputs
        return jax.lax.cond(is_active, lambda s: tuning.step(step_key, s, index),
                            lambda s: s, state), None

    return jax.lax.scan(one, state, (keys, indices, active))[0]


def _concatenate(recorded: list[dict]) -> dict[str, np.ndarray]:
    return {name: np.concatenate([r[name] for r in recorded], axis=1) for name in recorded[0]}


def _leaves(prefix: str, tree) -> dict[str, np.ndarray]:
    return {f"{prefix}_{i}": np.asarray(leaf) for i, leaf in enumerate(jax.tree.leaves(tree))}


def _save(path, key, states, parameters, recorded, done, warmup_seconds, sampling_seconds,
          warmup_done):
    draws = _concatenate(recorded)
    save_checkpoint(
        path, key, phase=np.array("sampling"), num_done=done, warmup_done=warmup_done,
        warmup_seconds=warmup_seconds,
        sampling_seconds=sampling_seconds, record_names=np.array(list(draws)),
        **_leaves("state", states), **_leaves("parameter", parameters),
        **{f"record_{name}": value for name, value in draws.items()},
    )


def _unflatten(like, arrays: dict, prefix: str):
    """The pytree shaped like ``like`` (arrays or shape structs) from ``prefix_i`` arrays."""
    leaves, structure = jax.tree.flatten(like)
    if any(f"{prefix}_{i}" not in arrays for i in range(len(leaves))):
        raise InputError(f"checkpoint lacks the sampler's {prefix}; remove it to start over")
    return jax.tree.unflatten(structure, [
        jnp.asarray(arrays[f"{prefix}_{i}"], dtype=leaf.dtype) for i, leaf in enumerate(leaves)])
