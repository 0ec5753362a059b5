"""The driver's warmup, in the three shapes a kernel can ask for.

* a :class:`~valuewalk.core.kernels.Tuning` warmup (NUTS's window adaptation): iterations a
  chunk at a time, a checkpoint of the tuning states after each (a resumed run continues from
  there), stopped early by the deadline with the parameters tuned so far;
* a one-call warmup (``Kernel.warmup``: MAMS, MCLMC), run to its end;
* neither: discarded steps of the kernel at its default parameters (PolicyWalk's burn-in), a
  chunk at a time, stopped early in the same way.

A warm start (parameters an earlier run tuned) re-tunes from them where the kernel's tuning can
start there (``Tuning.start_from``: NUTS's step size by dual averaging, its mass matrix kept),
and takes discarded steps at them otherwise.

Chain ``c`` warms up with ``split(warmup_key, C)[c]`` (tuning: iteration ``i`` uses
``split(split(warmup_key, C)[c], num_warmup)[i]``, as ``blackjax.window_adaptation`` does;
discarded step ``i`` uses ``split(fold_in(warmup_key, i), C)[c]``).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.errors import ValueWalkWarning
from valuewalk.core.kernels import Kernel
from valuewalk.core.progress import advance, tick
from valuewalk.core.resume import unflatten
from valuewalk.core.schedule import Schedule

__all__ = ["ChainFunctions", "WarmupResult", "default_parameters", "run_warmup"]


class ChainFunctions(NamedTuple):
    """The driver's compiled functions over all chains.

    Attributes
    ----------
    init : positions ``[C, ...]`` -> the kernel's chain states.
    run_chunk : ``(states, base_key, first, size, parameters) -> (states, (positions, info))``,
        steps ``first .. first + size - 1`` of every chain (one compiled shape of ``chunk``
        steps; those past ``size`` are skipped).
    steps : ``(states, keys [C, chunk], parameters, active [chunk]) -> (states, (positions,
        info))``, the program of ``run_chunk`` on given keys: the steps where ``active`` run.
    chunk : the compiled chunk's length.
    devices : the devices the chains are split over.
    over : ``(body, shared=0, extra=None) ->`` the compiled ``body`` over the chains, on the
        run's kernel builder and devices (:func:`valuewalk.core.chain_map.over_chains`); its
        calls take the data last.
    data : the target's data (the compiled programs' last argument).
    """

    init: Callable
    run_chunk: Callable
    steps: Callable
    chunk: int
    devices: list
    over: Callable
    data: Any


class WarmupResult(NamedTuple):
    """The chain states and parameters the draws start from, the warmup's seconds (with what
    a resumed warmup's earlier invocations spent) and the iterations run (``num_warmup``
    unless the deadline ended the warmup early)."""

    states: Any
    parameters: Any
    seconds: float
    iterations_done: int


class _WarmupChunks:
    """Iterating yields ``(first, size)`` of each chunk of iterations until the warmup or the
    deadline ends (one chunk at least); ``done`` is then the iterations run."""

    def __init__(self, num_warmup: int, chunk: int, schedule: Schedule, deadline: float,
                 bar, first: int = 0):
        self.num_warmup, self.chunk, self.schedule, self.deadline = (num_warmup, chunk,
                                                                     schedule, deadline)
        self.bar, self.first, self.done = bar, first, num_warmup

    def __iter__(self) -> Iterator[tuple[int, int]]:
        first, seconds_per_step, clock = self.first, None, self.schedule.clock
        while first < self.num_warmup:
            if first and clock() >= self.deadline:
                self.done = first
                warnings.warn(f"the time budget ended the warmup after {first} of "
                              f"{self.num_warmup} iterations", ValueWalkWarning, stacklevel=4)
                return
            size = self.schedule.next_chunk_size(min(self.chunk, self.num_warmup - first),
                                                 seconds_per_step, self.deadline)
            chunk_start = clock()
            yield first, size
            seconds_per_step = (clock() - chunk_start) / size
            first += size
            advance(self.bar, size, seconds_per_step, self.num_warmup - first,
                    self.deadline - clock(), compiled=first == self.first + size)


def default_parameters(kernel: Kernel, initial_positions):
    """The kernel's parameters before any warmup, per chain."""
    return jax.vmap(kernel.default_parameters)(initial_positions)


def run_warmup(kernel: Kernel, initial_positions, config, warmup_key, chains: ChainFunctions,
               schedule: Schedule, deadline: float, bar=None, resumed: dict | None = None,
               save_tuning: Callable | None = None, parameters=None) -> WarmupResult:
    """``config.num_warmup`` iterations per chain (``config``: the driver's
    :class:`~valuewalk.core.driver.ChainConfig`), in the kernel's shape (module docstring), or
    fewer where ``deadline`` (of ``schedule.clock``) ends the warmup. ``bar``: a progress bar
    or None. A tuning warmup calls ``save_tuning(tuning_states, iterations_done, seconds)``
    after each chunk and continues ``resumed``, a checkpoint in its warmup phase. Given
    ``parameters`` (per chain: a warm start), a kernel whose tuning can start from tuned
    parameters (``Tuning.start_from``: NUTS) re-tunes from them what can move with the data
    (NUTS: the step size; the mass matrix is kept); any other kernel takes discarded steps at
    them. A warm start is not resumed mid-warmup: it starts it again."""
    start = schedule.clock()
    if config.num_warmup == 0:
        return WarmupResult(chains.init(initial_positions),
                            default_parameters(kernel, initial_positions)
                            if parameters is None else parameters, 0.0, 0)
    if parameters is not None and (kernel.tuning is not None and kernel.tuning(
            config.num_warmup).start_from is not None):
        result = _tuning_warmup(kernel, initial_positions, config, warmup_key, chains,
                                schedule, deadline, bar, None, None,
                                start_parameters=parameters)
    elif parameters is not None:
        steps = _WarmupChunks(config.num_warmup, chains.chunk, schedule, deadline, bar)
        states, parameters = _burn_in(chains, initial_positions, warmup_key, steps, parameters)
        result = WarmupResult(states, parameters, 0.0, steps.done)
    elif kernel.tuning is not None:
        result = _tuning_warmup(kernel, initial_positions, config, warmup_key, chains,
                                schedule, deadline, bar, resumed, save_tuning)
    elif kernel.warmup is not None:
        result = _one_call_warmup(kernel, initial_positions, config, warmup_key, chains, bar)
    else:
        steps = _WarmupChunks(config.num_warmup, chains.chunk, schedule, deadline, bar)
        states, parameters = _burn_in(chains, initial_positions, warmup_key, steps,
                                      default_parameters(kernel, initial_positions))
        result = WarmupResult(states, parameters, 0.0, steps.done)
    if bar is not None:
        bar.close()
    return result._replace(seconds=result.seconds + schedule.clock() - start)


def _tuning_init_body(kernel: Kernel, num_steps: int, position):
    return kernel.tuning(num_steps).init(position)


def _tuning_start_body(kernel: Kernel, num_steps: int, position, parameters):
    return kernel.tuning(num_steps).start_from(position, parameters)


def _tuning_final_body(kernel: Kernel, num_steps: int, tuning_state):
    return kernel.tuning(num_steps).final(tuning_state)


def _one_call_body(kernel: Kernel, extra, rng_key, position):
    num_steps, one_step = extra
    return kernel.warmup(rng_key, position, num_steps, one_step)


def _tuning_warmup(kernel, initial_positions, config, warmup_key, chains: ChainFunctions,
                   schedule, deadline, bar, resumed, save_tuning,
                   start_parameters=None) -> WarmupResult:
    """The tuning warmup; its ``seconds`` are those of the invocations before this one.
    ``start_parameters``: a warm start's parameters per chain, where the tuning starts from
    them (``Tuning.start_from``).

    Where the kernel's tuning comes in two parts (``Tuning.parameters`` and ``adapt``), each
    iteration runs the sampling's own compiled program (``chains.steps``, its first step
    active) between two small programs, so the kernel's step, the largest program of a run,
    is compiled once, not once for the warmup and once for the draws; the iterations are
    those of ``Tuning.step``, one host call each."""
    num_warmup, start, data = config.num_warmup, schedule.clock(), chains.data
    chunk = min(config.chunk_size, num_warmup)
    tuning_init = chains.over(_tuning_init_body, extra=num_warmup)
    keys = jax.vmap(lambda k: jax.random.split(k, num_warmup))(
        jax.random.split(warmup_key, config.num_chains))
    tuning_chunk = (_split_tuning_chunk(chains, num_warmup, keys)
                    if kernel.tuning(num_warmup).adapt is not None
                    else chains.over(_tuning_chunk_body, shared=2, extra=num_warmup))
    previous_seconds, resumed_at = 0.0, 0
    if start_parameters is not None:
        tuning_states = chains.over(_tuning_start_body, extra=num_warmup)(
            initial_positions, start_parameters, data)
    elif resumed is None:
        tuning_states = tuning_init(initial_positions, data)
    else:
        tuning_states = unflatten(jax.eval_shape(tuning_init, initial_positions, data),
                                  resumed, "tuning")
        resumed_at = int(resumed["warmup_done"])
        previous_seconds = float(resumed["warmup_seconds"])
        if bar is not None:
            bar.update(resumed_at)
    steps = _WarmupChunks(num_warmup, chunk, schedule, deadline, bar, first=resumed_at)
    for first, step_count in steps:
        # one compiled shape: iterations past step_count are skipped
        indices = jnp.minimum(first + jnp.arange(chunk), num_warmup - 1)
        tuning_states = jax.block_until_ready(tuning_chunk(
            tuning_states, keys[:, indices], indices, jnp.arange(chunk) < step_count, data))
        if save_tuning is not None:
            save_tuning(tuning_states, first + step_count,
                        previous_seconds + schedule.clock() - start)
    positions, parameters = chains.over(_tuning_final_body, extra=num_warmup)(tuning_states,
                                                                             data)
    return WarmupResult(chains.init(jnp.asarray(np.asarray(positions))), parameters,
                        previous_seconds, steps.done)


def _one_call_warmup(kernel, initial_positions, config, warmup_key, chains: ChainFunctions,
                     bar) -> WarmupResult:
    # no host callback in the compiled warmup without a progress bar
    one_step = None if bar is None else functools.partial(tick, bar)
    warm = chains.over(_one_call_body, extra=(config.num_warmup, one_step))
    positions, parameters = warm(jax.random.split(warmup_key, config.num_chains),
                                 initial_positions, chains.data)
    return WarmupResult(chains.init(jnp.asarray(np.asarray(positions))), parameters, 0.0,
                        config.num_warmup)


def _burn_in(chains: ChainFunctions, initial_positions, warmup_key, steps: _WarmupChunks,
             parameters):
    """``(states, parameters)`` after the discarded steps."""
    states = chains.init(initial_positions)
    for first, step_count in steps:
        states, _ = jax.block_until_ready(chains.run_chunk(states, warmup_key, first,
                                                           step_count, parameters))
    return states, parameters


def _iteration_keys(key_table, index, chunk: int):
    """``[chunk]`` keys, all iteration ``index``'s (the sampling chunk runs its first step)."""
    return jnp.repeat(key_table[index][None], chunk, axis=0)


def _tuning_parameters_body(kernel: Kernel, extra, tuning_state, key_table, index):
    """``((chain state, parameters), keys)`` iteration ``index`` steps from and with."""
    num_steps, chunk = extra
    return (kernel.tuning(num_steps).parameters(tuning_state),
            _iteration_keys(key_table, index, chunk))


def _tuning_adapt_body(kernel: Kernel, extra, tuning_state, chain_state, infos, key_table,
                       index):
    """``(tuning state, (chain state, parameters), keys)`` after iteration ``index``, whose
    step was the first of a sampling chunk (``infos`` the chunk's, ``[chunk, ...]``), and the
    keys of iteration ``index + 1``."""
    num_steps, chunk = extra
    tuning = kernel.tuning(num_steps)
    tuning_state = tuning.adapt(tuning_state, chain_state,
                                jax.tree.map(lambda leaf: leaf[0], infos), index)
    following = jnp.minimum(index + 1, num_steps - 1)
    return (tuning_state, tuning.parameters(tuning_state),
            _iteration_keys(key_table, following, chunk))


def _split_tuning_chunk(chains: ChainFunctions, num_warmup: int, key_table) -> Callable:
    """A tuning chunk's function, ``(tuning states, keys, indices [n], active [n], data) ->
    tuning states`` (``keys`` unused: iteration ``i`` of chain ``c`` uses ``key_table[c, i]``),
    as the iterations of a two-part tuning: the kernel's step (the first of ``chains.steps``)
    then ``adapt``."""
    extra = (num_warmup, chains.chunk)
    parameters_of = chains.over(_tuning_parameters_body, shared=1, extra=extra)
    adapt = chains.over(_tuning_adapt_body, shared=1, extra=extra)
    first_only = np.arange(chains.chunk) == 0

    def run(tuning_states, keys, indices, active, data):
        indices, count = np.asarray(indices), int(np.sum(np.asarray(active)))
        (chain_states, parameters), step_keys = parameters_of(
            tuning_states, key_table, np.int32(indices[0]), data)
        for index in indices[:count]:
            chain_states, (_, infos) = chains.steps(chain_states, step_keys, parameters,
                                                    first_only)
            tuning_states, (chain_states, parameters), step_keys = adapt(
                tuning_states, chain_states, infos, key_table, np.int32(index), data)
        return tuning_states

    return run


def _tuning_chunk_body(kernel: Kernel, num_steps: int, state, keys, indices, active):
    """Tuning iterations ``indices`` of one chain (``keys`` [n], ``indices`` [n], ``active``
    [n] shared by the chains: inactive iterations are skipped and leave the state as it is)."""
    tuning = kernel.tuning(num_steps)

    def one(state, inputs):
        step_key, index, is_active = inputs
        return jax.lax.cond(is_active, lambda s: tuning.step(step_key, s, index),
                            lambda s: s, state), None

    return jax.lax.scan(one, state, (keys, indices, active))[0]
