"""Demonstrations as Minari datasets, the offline-RL ecosystem's format.

A Minari dataset is a directory holding ``data/`` (``metadata.json`` and the episodes, HDF5 by
default). Each episode stores ``observations [T + 1, d]`` (the last is the final successor),
``actions [T]`` (``[T, k]`` for Box actions), ``rewards``, ``terminations`` and ``truncations``
``[T]``. It maps onto :class:`valuewalk.data.transitions.Transitions` one to one:
``observations = obs[:-1]``, ``next_observations = obs[1:]``, ``returns = sum(rewards)``, the
episodes numbered in the dataset's order.

Sources (``control run --demos``): a dataset directory (or its ``data/`` directory), or
``minari:DATASET_ID`` for a dataset in the local Minari database (``MINARI_DATASETS_PATH``, by
default ``~/.minari/datasets``). Nothing is downloaded.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from contextlib import contextmanager

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.core.extras import import_optional

__all__ = [
    "ID_PREFIX", "REQUIRED_FIELDS", "is_minari_source", "default_dataset_id", "write_minari",
    "read_minari",
]

ID_PREFIX = "minari:"
REQUIRED_FIELDS = ("observations", "actions", "rewards", "terminations", "truncations")


def is_minari_source(source: str | os.PathLike) -> bool:
    """A ``minari:`` id, or a directory (demonstration ``.npz`` files are files)."""
    return str(source).startswith(ID_PREFIX) or os.path.isdir(source)


def default_dataset_id(env_id: str, seed: int) -> str:
    """``valuewalk/<env name, lower case>/expert-seed<seed>-v0``."""
    name = env_id.split("/")[-1].rsplit("-v", 1)[0].lower()
    return f"valuewalk/{name}/expert-seed{seed}-v0"


@contextmanager
def _datasets_root(path: str):
    """Point Minari's local database at ``path`` for the duration (its writer has no path
    argument)."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = path
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def write_minari(out_dir: str | os.PathLike, episodes, env_id: str, dataset_id: str,
                 algorithm_name: str) -> None:
    """Write demonstrations as a Minari dataset in ``out_dir`` (which must not exist).

    ``episodes``: :class:`~valuewalk.data.transitions.Transitions` with their per-step
    ``rewards`` (as :func:`valuewalk.continuous.experts.generate_demonstrations` gives them).
    ``env_id`` is registered with gymnasium (valuewalk's own environments are once
    :mod:`valuewalk.continuous.environments` is imported, as generating their demonstrations
    does); the dataset stores its observations and actions in the dtypes of its spaces.
    The dataset is built in a temporary directory beside ``out_dir`` and moved there when
    complete, so an interrupted or concurrent run never leaves a half-written dataset under that
    name.
    """
    minari = import_optional("minari")
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except ValueError:
        raise InputError(f"malformed Minari dataset id {dataset_id!r}: ids read "
                         "(namespace/)name-v(version), e.g. mine/cartpole-expert-v0") from None
    out_dir = os.path.abspath(out_dir)
    if os.path.exists(out_dir):
        raise InputError(f"{out_dir} exists; a Minari dataset is written to a new directory")
    parent = os.path.dirname(out_dir)
    if not os.path.isdir(parent):
        raise InputError(f"output directory {parent} does not exist")
    if episodes.rewards is None:
        raise InputError("a Minari dataset needs the per-step rewards, and these transitions "
                         "have none")
    gym = import_optional("gymnasium")
    try:
        env = gym.make(env_id)
    except Exception as error:  # gymnasium raises several types for unknown ids
        message = (str(error).splitlines() or [""])[0].strip() or type(error).__name__
        raise InputError(f"cannot make environment {env_id!r}: {message}") from None
    dtypes = env.observation_space.dtype, env.action_space.dtype  # stored as the spaces say
    env.close()
    buffers = []
    for index in range(episodes.num_episodes):
        rows = np.flatnonzero(episodes.episode == index)
        observations = np.concatenate([episodes.observations[rows],
                                       episodes.next_observations[rows[-1:]]])
        buffers.append(EpisodeBuffer(
            id=index, observations=observations.astype(dtypes[0]),
            actions=episodes.actions[rows].astype(dtypes[1]),
            rewards=episodes.rewards[rows].astype(np.float64),
            terminations=episodes.terminated[rows], truncations=episodes.truncated[rows]))
    staging = tempfile.mkdtemp(prefix=".minari-", dir=parent)
    try:
        with _datasets_root(staging), warnings.catch_warnings():
            # Minari's advice to publishers (code permalink, author e-mail, evaluation env)
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            minari.create_dataset_from_buffers(
                dataset_id, buffers, env=env_id, algorithm_name=algorithm_name,
                author="valuewalk", description=f"{len(buffers)} expert episodes of {env_id} "
                                                "from valuewalk demos generate",
                data_format="hdf5")
        os.replace(os.path.join(staging, dataset_id), out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _open(source: str):
    minari = import_optional("minari")

    try:
        if source.startswith(ID_PREFIX):
            return minari.load_dataset(source[len(ID_PREFIX):], download=False)
        data = os.path.join(source, "data")
        return minari.MinariDataset(data if os.path.isdir(data) else source)
    except InputError:
        raise
    except Exception as error:  # Minari raises many kinds; the user needs one line
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise InputError(f"cannot read Minari dataset {source}: {reason}") from None


def read_minari(source: str | os.PathLike, env_id: str | None = None) -> dict:
    """The flat transitions of a Minari dataset (the keys of
    :class:`~valuewalk.data.transitions.Transitions`).

    Refused in one line: a source that is not a readable dataset, observations that are not a
    1-D Box, actions that are neither Discrete nor a 1-D Box, an episode without one of the
    fields of ``REQUIRED_FIELDS`` or with inconsistent lengths, and (when ``env_id`` is given) a
    dataset recorded in another environment.
    """
    gym = import_optional("gymnasium")
    source = str(source)
    dataset = _open(source)
    observation_space, action_space = dataset.observation_space, dataset.action_space
    if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
        raise InputError(f"Minari dataset {source} has observation space {observation_space}; "
                         "valuewalk needs a 1-D Box")
    discrete = isinstance(action_space, gym.spaces.Discrete)
    if not discrete and not (isinstance(action_space, gym.spaces.Box)
                             and len(action_space.shape) == 1):
        raise InputError(f"Minari dataset {source} has action space {action_space}; valuewalk "
                         "needs Discrete or a 1-D Box")
    recorded = dataset.spec.env_spec.id if dataset.spec.env_spec is not None else None
    if env_id is not None and recorded is not None and recorded != env_id:
        raise InputError(f"Minari dataset {source} was recorded in {recorded}, not {env_id}")
    if dataset.total_episodes == 0:
        raise InputError(f"Minari dataset {source} has no episodes")
    parts = {key: [] for key in ("observations", "actions", "next_observations", "terminated",
                                 "truncated", "episode")}
    returns = []
    try:
        episodes = list(dataset.iterate_episodes())
    except Exception as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise InputError(f"cannot read the episodes of Minari dataset {source}: "
                         f"{reason}") from None
    for number, episode in enumerate(episodes):
        fields = _episode_fields(episode, f"Minari dataset {source}: episode {number}")
        length = len(fields["actions"])
        parts["observations"].append(fields["observations"][:-1])
        parts["next_observations"].append(fields["observations"][1:])
        parts["actions"].append(fields["actions"])
        parts["terminated"].append(fields["terminations"])
        parts["truncated"].append(fields["truncations"])
        parts["episode"].append(np.full(length, number))
        returns.append(float(np.sum(fields["rewards"])))
    data = {key: np.concatenate(value) for key, value in parts.items()}
    if discrete:
        data["actions"] = data["actions"].reshape(-1)
    data["returns"] = np.asarray(returns)
    return data


def _episode_fields(episode, label: str) -> dict[str, np.ndarray]:
    """The ``REQUIRED_FIELDS`` of one Minari episode as arrays, their lengths checked (one
    line naming ``label`` otherwise)."""
    fields = {}
    for name in REQUIRED_FIELDS:
        value = getattr(episode, name, None)
        if value is None or isinstance(value, dict | tuple):
            raise InputError(f"{label} has no array field {name!r}")
        fields[name] = np.asarray(value)
    length = len(fields["actions"])
    if length == 0:
        raise InputError(f"{label} has no steps")
    if len(fields["observations"]) != length + 1:
        raise InputError(f"{label} has {len(fields['observations'])} observations for {length} "
                         "actions (Minari stores one more observation than actions)")
    for name in ("rewards", "terminations", "truncations"):
        if fields[name].shape != (length,):
            raise InputError(f"{label} has {name} of shape {fields[name].shape} for {length} "
                             "actions")
    return fields
