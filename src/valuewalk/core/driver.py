"""The one driver: runs any :class:`~valuewalk.core.kernels.Kernel` over chains.

Warmup (the kernel's own, or discarded steps) with a live progress bar, then draws in chunks:
each chunk is one compiled ``lax.scan`` over the chains (``vmap``, or one after another for
kernels that ask for it), with progress and a checkpoint between chunks. What a kernel reports
is recorded by name: ``position`` and every field of its Info. The loop is here; its parts are
:mod:`~valuewalk.core.schedule` (chunk sizes, the deadline, the clock),
:mod:`~valuewalk.core.warmup` (the three warmup shapes), :mod:`~valuewalk.core.resume` (what a
checkpoint holds) and :mod:`~valuewalk.core.chain_map` (the chains over vmap or devices, their
keys).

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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.chain_map import FixedKernel, chain_keys, over_chains
from valuewalk.core.checkpoints import digest, held_lock, load_checkpoint
from valuewalk.core.devices import chain_devices
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import Kernel
from valuewalk.core.options import option
from valuewalk.core.progress import advance, progress_bar, sampler_stats
from valuewalk.core.resume import (
    Sampling,
    checkpointed_seconds,
    concatenate,
    in_sampling,
    resumed_sampling,
    save_sampling,
    save_warmup,
)
from valuewalk.core.schedule import Schedule
from valuewalk.core.warmup import ChainFunctions, default_parameters, run_warmup

__all__ = [
    "ChainConfig", "ChainRun", "Convergence", "budget_text", "checkpoint_key", "Monitor",
    "run_chains", "convergence_of",
]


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

    num_chains: int = option(4, "number of chains")
    num_warmup: int = option(1000, "warmup iterations per chain")
    num_samples: int = option(1000, "kept draws per chain")
    seed: int = option(0, "random seed")
    chunk_size: int = option(100, "draws per compiled call", cli=False)
    progress: bool = option(True, "hide progress bars")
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


def budget_text(config: ChainConfig) -> str:
    """``"4 chains, warmup 300, 200 draws at least, then on until ESS 400 and R-hat 1.01,
    within 120 min"``: a run's chains and budget in words (for its first line)."""
    text = (f"{config.num_chains} chains, warmup {config.num_warmup}, {config.num_samples} "
            "draws")
    if config.target_ess is not None:
        text += (f" at least, then on until ESS {config.target_ess:g} and R-hat "
                 f"{config.max_rhat:g}")
    if config.max_minutes is not None:
        text += f", within {config.max_minutes:g} min"
    return text


def checkpoint_key(kernel: Kernel, config: ChainConfig, shape: tuple, fingerprint: str) -> str:
    """Digest of everything a resumed run must share with the first (not the sample count)."""
    return digest(fingerprint, kernel.name, sorted(kernel.settings.items()), config.num_chains,
                  config.num_warmup, config.seed, tuple(shape))


Monitor = Callable[[dict[str, np.ndarray]], np.ndarray]


def run_chains(
    kernel: Kernel | Callable[[Any], Kernel],
    initial_positions: np.ndarray,
    config: ChainConfig,
    checkpoint_path: str | os.PathLike | None = None,
    fingerprint: str = "",
    monitor: Monitor | None = None,
    split_vmapped_chains: bool = False,
    schedule: Schedule = Schedule(),
    data: Any = (),
    initial_parameters: Any = None,
) -> ChainRun:
    """Run ``config.num_chains`` chains of ``kernel`` from ``initial_positions [C, ...]``.

    ``kernel``: a :class:`~valuewalk.core.kernels.Kernel`, or a kernel builder
    ``kernel_of(data) -> Kernel`` (hashable, equal exactly when it builds the same kernel;
    :class:`~valuewalk.core.model.KernelOf`), called inside the compiled programs on
    ``data`` (a pytree of arrays, the target's data): programs are compiled once per builder
    and data shapes (:mod:`valuewalk.core.chain_map`).

    ``fingerprint`` names the target (data and model): a checkpoint written for another
    fingerprint, kernel setting or driver setting is refused instead of resumed.
    ``monitor(draws) -> [C, N, ...]`` gives the quantities whose convergence counts (e.g. the
    rewards of every draw; default: the positions); with ``config.target_ess`` set the run
    draws until they converge (see :class:`ChainConfig`). It must act on each draw alone: the
    driver applies it to each chunk of draws once, as the chunk comes, and joins the results.
    ``split_vmapped_chains``: split vmapped chains over the local devices too (see
    :func:`valuewalk.core.devices.chain_devices`; chains mapped one after another always are).
    ``schedule``: how chunks are sized, and the clock of the budget and the recorded seconds
    (:class:`~valuewalk.core.schedule.Schedule`; it does not change the draws).
    ``initial_parameters``: the kernel's parameters per chain (a pytree of ``[C, ...]``
    arrays, as :attr:`ChainRun.parameters`: a warm start from an earlier run's tuning); the
    warmup is then ``config.num_warmup`` iterations from these parameters, which re-tune what
    the kernel's tuning can re-tune from them (``Tuning.start_from``; NUTS: the step size, the
    mass matrix kept) and are discarded steps at them for any other kernel
    (:mod:`valuewalk.core.warmup`); the draws are a fixed kernel's, as after a tuning warmup.
    """
    initial_positions = jnp.asarray(initial_positions)
    kernel_of = kernel if not isinstance(kernel, Kernel) else FixedKernel(kernel)
    kernel = kernel_of(data)
    if initial_positions.shape[0] != config.num_chains:
        raise InputError(f"expected {config.num_chains} initial positions, got "
                         f"{initial_positions.shape[0]}")
    key = checkpoint_key(kernel, config, initial_positions.shape, fingerprint)
    if initial_parameters is not None:  # they change the draws: a checkpoint must match them
        initial_parameters = jax.device_put(initial_parameters)
        key = digest(key, *(np.asarray(leaf) for leaf in jax.tree.leaves(initial_parameters)))
    run = _Run(kernel_of, kernel, data, config, checkpoint_path, key,
               monitor or (lambda draws: draws["position"]), schedule, initial_parameters)
    if checkpoint_path is None:
        return _run(run, initial_positions, split_vmapped_chains)
    with held_lock(checkpoint_path):
        return _run(run, initial_positions, split_vmapped_chains)


def convergence_of(values: np.ndarray, config: ChainConfig) -> Convergence:
    """R-hat and ESS of ``values [C, N, ...]`` against the config's rule."""
    from valuewalk.core.diagnostics import ESS_PER_CHAIN_LIMIT, max_rhat_and_min_ess

    rhat, ess = max_rhat_and_min_ess(values)
    target = config.target_ess or ESS_PER_CHAIN_LIMIT * config.num_chains
    single_chain = values.shape[0] == 1
    converged = bool(np.isfinite(ess) and ess >= target
                     and (single_chain or (np.isfinite(rhat) and rhat <= config.max_rhat)))
    return Convergence(float(rhat), float(ess), converged)


class _Run(NamedTuple):
    """What every phase of one run shares: the kernel's builder, the kernel it builds on the
    data (read on the host: its name, settings, warmup shape), the data."""

    kernel_of: Callable
    kernel: Kernel
    data: Any
    config: ChainConfig
    checkpoint_path: str | os.PathLike | None
    key: str  # the checkpoint's
    monitor: Monitor
    schedule: Schedule
    initial_parameters: Any = None  # a warm start's (run_chains)


def _init_body(kernel: Kernel, extra, position, key):
    return kernel.init(position, key)


def _chunk_body(kernel: Kernel, extra, state, keys, parameters, active):
    """``len(keys)`` steps of one chain; steps where ``active`` (shared by the chains, so a
    real branch under ``vmap``) is False are skipped: they cost nothing and leave the state as
    it is."""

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


def _chain_functions(kernel_of, kernel: Kernel, data, config: ChainConfig, warmup_key,
                     split_vmapped_chains: bool) -> ChainFunctions:
    num_chains = config.num_chains
    init_keys = jax.random.split(jax.random.fold_in(warmup_key, 1), num_chains)
    devices = chain_devices(num_chains, kernel.chain_map, split_vmapped_chains)
    over = functools.partial(over_chains, kernel_of, chain_map=kernel.chain_map,
                             devices=devices)
    init_chains_with_keys = over(_init_body)

    def init_chains(positions):
        return init_chains_with_keys(positions, init_keys, data)

    chunk_chains = over(_chunk_body, shared=1)
    chunk = min(config.chunk_size, config.num_samples)

    def steps(states, keys, parameters, active):
        return chunk_chains(states, keys, parameters, active, data)

    def run_chunk(states, base_key, first, size, parameters):
        # Keys for a whole chunk keep one compiled shape; steps past ``size`` are skipped.
        keys = chain_keys(base_key, first, chunk, num_chains)
        return steps(states, keys, parameters, jnp.arange(chunk) < size)

    return ChainFunctions(init_chains, run_chunk, steps, chunk, devices, over, data)


def _run(run: _Run, initial_positions, split_vmapped_chains: bool) -> ChainRun:
    kernel, config = run.kernel, run.config
    warmup_key, sampling_key = jax.random.split(jax.random.key(config.seed))
    chains = _chain_functions(run.kernel_of, kernel, run.data, config, warmup_key,
                              split_vmapped_chains)
    resumed = load_checkpoint(run.checkpoint_path, run.key, required=("warmup_seconds",))
    resumed_seconds = checkpointed_seconds(resumed)
    # The budget is the run's, over all its invocations: a resumed run has what the earlier
    # ones left of it.
    deadline = run.schedule.deadline(run.schedule.clock(), config.max_minutes, resumed_seconds)
    sampling = _start_sampling(run, initial_positions, chains, warmup_key, deadline, resumed)
    sampling, monitored, sampling_seconds = _draw(run, sampling, chains, sampling_key,
                                                  deadline)
    return ChainRun(concatenate(sampling.recorded), jax.tree.map(np.asarray,
                                                                 sampling.parameters),
                    sampling.warmup_seconds, sampling_seconds,
                    convergence_of(monitored, config), monitored, len(chains.devices),
                    sampling.warmup_done, resumed_seconds)


def _start_sampling(run: _Run, initial_positions, chains: ChainFunctions, warmup_key,
                    deadline: float, resumed: dict | None) -> Sampling:
    """The sampling phase a checkpoint holds, or the one a warmup (resumed where the
    checkpoint is in its warmup) leads to."""
    kernel, config = run.kernel, run.config
    if in_sampling(resumed):
        sampling = resumed_sampling(resumed, jax.eval_shape(chains.init, initial_positions),
                                    default_parameters(kernel, initial_positions),
                                    config.num_warmup,
                                    config.num_samples if config.target_ess is None else None)
        say_resumed(run.checkpoint_path, f"{sampling.done} draws a chain after the warmup",
                    config.progress)
        return sampling
    if resumed is not None:
        done = int(resumed.get("warmup_done", 0))
        say_resumed(run.checkpoint_path, f"warmup iteration {done} of {config.num_warmup}",
                    config.progress)
    save_tuning = (None if run.checkpoint_path is None
                   else functools.partial(save_warmup, run.checkpoint_path, run.key))
    bar = progress_bar(config.num_warmup, "warmup", config.progress)
    warm = run_warmup(kernel, initial_positions, config, warmup_key, chains, run.schedule,
                      deadline, bar, resumed, save_tuning, run.initial_parameters)
    return Sampling(warm.states, warm.parameters, 0, [], warm.seconds, 0.0,
                    warm.iterations_done)


def say_resumed(path, where: str, progress: bool) -> None:
    """A resumed run says where it resumed: on stderr beside the bars (``progress``), and in
    an INFO record of the ``valuewalk`` logger."""
    import logging
    import sys

    line = f"resuming from the checkpoint {path}: {where}"
    logging.getLogger("valuewalk").info(line)
    if progress:
        print(line, file=sys.stderr, flush=True)


def _draw(run: _Run, sampling: Sampling, chains: ChainFunctions, sampling_key,
          deadline: float) -> tuple[Sampling, np.ndarray, float]:
    """Draws in chunks until ``config.num_samples`` (and, with a target ESS, convergence) or
    the deadline (a chunk at least, unless the checkpoint had draws): ``(the sampling phase,
    the monitored values [C, N, ...], the draws' seconds over the invocations)``. A checkpoint
    after every chunk and at the end."""
    config, clock = run.config, run.schedule.clock
    monitored = [np.asarray(run.monitor(chunk)) for chunk in sampling.recorded]
    sample_start = clock()
    bar = progress_bar(config.num_samples, "sampling", config.progress)
    if bar is not None and sampling.done:
        bar.update(sampling.done)

    def seconds():
        return sampling.previous_seconds + clock() - sample_start

    seconds_per_draw = None
    resumed_chunks = len(sampling.recorded)
    status = _status(sampling.done, monitored, config)
    divergences = sum(int(np.sum(c["diverging"])) for c in sampling.recorded if "diverging" in c)
    while (not _enough(sampling.done, status, config)
           and (clock() < deadline or not sampling.recorded)):
        done = sampling.done
        size = chains.chunk if done >= config.num_samples else min(chains.chunk,
                                                                   config.num_samples - done)
        size = run.schedule.next_chunk_size(size, seconds_per_draw, deadline)
        if bar is not None:
            bar.total = max(bar.total, done + size)
        chunk_start = clock()
        states, (positions, info) = chains.run_chunk(sampling.states, sampling_key, done, size,
                                                     sampling.parameters)
        jax.block_until_ready(positions)
        seconds_per_draw = (clock() - chunk_start) / size
        record = {"position": positions, **info._asdict()}
        chunk = {name: np.asarray(value)[:, :size] for name, value in record.items()}
        monitored.append(np.asarray(run.monitor(chunk)))
        sampling = sampling._replace(states=states, done=done + size,
                                     recorded=[*sampling.recorded, chunk])
        status = _status(sampling.done, monitored, config)
        divergences += int(np.sum(chunk["diverging"])) if "diverging" in chunk else 0
        details = sampler_stats(chunk, divergences)
        if status is not None:
            details += f", R-hat {status.max_rhat:.3f}, ESS {status.min_ess:.0f}"
        remaining = config.num_samples - sampling.done
        if remaining <= 0 and status is not None and not status.converged:
            remaining = None  # drawing on towards the target ESS
        advance(bar, size, seconds_per_draw, remaining, deadline - clock(), details,
                compiled=len(sampling.recorded) == 1 + resumed_chunks)
        if run.checkpoint_path is not None:
            save_sampling(run.checkpoint_path, run.key, sampling, seconds())
    if bar is not None:
        bar.close()
    sampling_seconds = seconds()
    if run.checkpoint_path is not None:
        save_sampling(run.checkpoint_path, run.key, sampling, sampling_seconds)
    return sampling, np.concatenate(monitored, axis=1), sampling_seconds


def _status(done: int, monitored: list, config: ChainConfig) -> Convergence | None:
    """The convergence of the draws so far, where a target ESS makes it decide whether to go
    on (``num_samples`` drawn already); else None."""
    if config.target_ess is None or done < config.num_samples or not monitored:
        return None
    return convergence_of(np.concatenate(monitored, axis=1), config)


def _enough(done: int, status: Convergence | None, config: ChainConfig) -> bool:
    """Whether the draws are enough: ``num_samples`` of them, and with a target ESS, converged
    (``status``, from :func:`_status`)."""
    if done < config.num_samples:
        return False
    return config.target_ess is None or (status is not None and status.converged)
