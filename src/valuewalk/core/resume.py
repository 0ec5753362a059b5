"""What the driver's checkpoints hold, and a sampling run rebuilt from one.

A checkpoint (:mod:`valuewalk.core.checkpoints` writes it atomically, under a key) is a flat
dict of arrays: pytrees as numbered leaves (``state_0``, ``state_1``, ...), the records so far
as ``record_NAME`` with ``record_names``, and the bookkeeping (``phase``, ``num_done``,
``warmup_done``, ``warmup_seconds``, ``sampling_seconds``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.checkpoints import save_checkpoint
from valuewalk.core.errors import InputError

__all__ = [
    "leaves", "unflatten", "checkpointed_seconds", "concatenate", "Sampling", "in_sampling",
    "resumed_sampling", "save_sampling", "save_warmup",
]


def leaves(prefix: str, tree) -> dict[str, np.ndarray]:
    """``{prefix_i: leaf i}`` of a pytree."""
    return {f"{prefix}_{i}": np.asarray(leaf) for i, leaf in enumerate(jax.tree.leaves(tree))}


def unflatten(like, arrays: dict, prefix: str):
    """The pytree shaped like ``like`` (arrays or shape structs) from ``prefix_i`` arrays."""
    flat, structure = jax.tree.flatten(like)
    if any(f"{prefix}_{i}" not in arrays for i in range(len(flat))):
        raise InputError(f"checkpoint lacks the sampler's {prefix}; remove it to start over")
    return jax.tree.unflatten(structure, [
        jnp.asarray(arrays[f"{prefix}_{i}"], dtype=leaf.dtype) for i, leaf in enumerate(flat)])


def checkpointed_seconds(resumed: dict | None) -> float:
    """Sampler seconds (warmup and draws) that the invocations before this one spent, as
    their last checkpoint recorded them (0 without a checkpoint)."""
    if resumed is None:
        return 0.0
    sampling = resumed["sampling_seconds"] if "sampling_seconds" in resumed else 0.0
    return float(resumed["warmup_seconds"]) + float(sampling)


def concatenate(recorded: list[dict]) -> dict[str, np.ndarray]:
    """The chunks' records joined along the draws (axis 1)."""
    return {name: np.concatenate([r[name] for r in recorded], axis=1) for name in recorded[0]}


class Sampling(NamedTuple):
    """A sampling phase so far: the chain states and parameters, the draws done and their
    records (a list of chunks, each ``name -> [C, n, ...]``), and the seconds of the warmup,
    of the draws of earlier invocations, and the warmup's iterations."""

    states: Any
    parameters: Any
    done: int
    recorded: list
    warmup_seconds: float
    previous_seconds: float
    warmup_done: int


def in_sampling(resumed: dict | None) -> bool:
    """Whether a loaded checkpoint is past its warmup."""
    return resumed is not None and str(resumed.get("phase", "sampling")) == "sampling"


def resumed_sampling(resumed: dict, states_like, parameters_like, num_warmup: int,
                     max_done: int | None) -> Sampling:
    """The sampling phase a checkpoint holds (``max_done``: keep at most this many draws, or
    all of them with None). Checkpoints written before ``warmup_done`` was recorded come from
    whole warmups."""
    done = int(resumed["num_done"])
    if max_done is not None:
        done = min(done, max_done)
    recorded = [{str(name): resumed[f"record_{name}"][:, :done]
                 for name in resumed["record_names"]}]
    return Sampling(unflatten(states_like, resumed, "state"),
                    unflatten(parameters_like, resumed, "parameter"), done, recorded,
                    float(resumed["warmup_seconds"]), float(resumed["sampling_seconds"]),
                    int(resumed.get("warmup_done", num_warmup)))


def save_sampling(path, key: str, sampling: Sampling, sampling_seconds: float) -> None:
    """Write a sampling phase (its draws' seconds so far: ``sampling_seconds``)."""
    draws = concatenate(sampling.recorded)
    save_checkpoint(
        path, key, phase=np.array("sampling"), num_done=sampling.done,
        warmup_done=sampling.warmup_done, warmup_seconds=sampling.warmup_seconds,
        sampling_seconds=sampling_seconds, record_names=np.array(list(draws)),
        **leaves("state", sampling.states), **leaves("parameter", sampling.parameters),
        **{f"record_{name}": value for name, value in draws.items()},
    )


def save_warmup(path, key: str, tuning_states, warmup_done: int, seconds: float) -> None:
    """Write a tuning warmup's states after ``warmup_done`` iterations."""
    save_checkpoint(path, key, phase=np.array("warmup"), warmup_done=warmup_done,
                    warmup_seconds=seconds, **leaves("tuning", tuning_states))
