"""Every file reader, fed random malformed input (hypothesis): wrong dtypes and shapes, NaN and
inf, missing and extra keys, truncated and foreign files. Each either reads the file or raises
one :class:`~valuewalk.core.errors.InputError` whose message is one line; nothing else escapes
(no traceback of NumPy, netCDF, HDF5 or Minari reaches a user)."""

import os
import pathlib
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from valuewalk.core.errors import InputError
from valuewalk.core.results import load_posterior
from valuewalk.data.demonstrations import load_demonstrations
from valuewalk.data.transitions import KEYS as TRANSITION_KEYS
from valuewalk.data.transitions import load_transitions
from valuewalk.tabular.mdp.io import load_mdp, load_mdp_structure

FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

DTYPES = ("int64", "int8", "float64", "float32", "bool", "complex128", "<U3")
SPECIAL = (0.0, 1.0, -1.0, 0.5, 2.0, 3.0, np.nan, np.inf, -np.inf, 1e300, -7.0)


@st.composite
def arrays(draw):
    """A small array of any of ``DTYPES``, 0 to 3 dimensions, values among ``SPECIAL`` and
    small integers (so that shapes and indices sometimes fit)."""
    shape = tuple(draw(st.lists(st.integers(0, 4), max_size=3)))
    size = int(np.prod(shape, dtype=int))
    values = draw(st.lists(st.sampled_from(SPECIAL + (0.0, 1.0, 2.0)), min_size=size,
                           max_size=size))
    dtype = draw(st.sampled_from(DTYPES))
    raw = np.array(values, dtype=np.float64).reshape(shape)
    if dtype == "<U3":
        return raw.astype(str).astype(dtype)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.nan_to_num(raw, nan=0, posinf=127, neginf=-127).astype(dtype) if \
            dtype.startswith("int") else raw.astype(dtype)


def archives(keys):
    """Archives of some of ``keys`` (missing ones), maybe an extra key, random arrays."""
    return st.dictionaries(st.sampled_from((*keys, "extra", "gamma")), arrays(), max_size=8)


def assert_reads_or_one_line_error(read, path):
    try:
        read(path)
    except InputError as error:
        message = str(error)
        assert message and "\n" not in message, message
        assert "Traceback" not in message


def assert_reader_on_bytes(name: str, content: bytes) -> None:
    """The reader of ``name``'s kind on a file holding ``content``."""
    handle, path = tempfile.mkstemp(suffix=pathlib.Path(name).suffix)
    os.close(handle)
    pathlib.Path(path).write_bytes(content)
    try:
        assert_reads_or_one_line_error(READERS[name], path)
    finally:
        os.remove(path)


def write_npz(arrays_by_key) -> str:
    handle, path = tempfile.mkstemp(suffix=".npz")
    os.close(handle)
    np.savez(path, **arrays_by_key)
    return path


def assert_readers_on_archive(contents: dict, *readers) -> None:
    """Each of ``readers`` on an ``.npz`` archive of ``contents``."""
    path = write_npz(contents)
    try:
        for read in readers:
            assert_reads_or_one_line_error(read, path)
    finally:
        os.remove(path)


MDP_KEYS = ("transitions", "gamma", "terminal", "num_states", "num_actions", "successors",
            "successor_probabilities", "true_reward")


@FUZZ
@given(archives(MDP_KEYS))
def test_mdp_readers_on_random_archives(contents):
    assert_readers_on_archive(contents, load_mdp, load_mdp_structure)


@FUZZ
@given(archives(("states", "actions", "episode", "next_states")))
def test_demonstrations_reader_on_random_archives(contents):
    assert_readers_on_archive(contents, load_demonstrations)


@FUZZ
@given(archives((*TRANSITION_KEYS, "rewards")))
def test_transitions_reader_on_random_archives(contents):
    assert_readers_on_archive(contents, load_transitions)


def valid_transitions() -> dict:
    rng = np.random.default_rng(0)
    observations = rng.normal(size=(6, 2))
    return {"observations": observations, "actions": np.array([0, 1, 0, 1, 1, 0]),
            "next_observations": np.r_[observations[1:], rng.normal(size=(1, 2))],
            "terminated": np.array([0, 0, 1, 0, 0, 0], bool),
            "truncated": np.array([0, 0, 0, 0, 0, 1], bool),
            "episode": np.array([0, 0, 0, 1, 1, 1]), "returns": np.array([1.0, 2.0])}


@FUZZ
@given(st.sampled_from(TRANSITION_KEYS), arrays())
def test_transitions_reader_with_one_field_replaced(key, value):
    """A valid file with one field replaced by a random array: the closest a malformed file
    gets to passing, so the checks behind the first ones are reached."""
    assert_readers_on_archive({**valid_transitions(), key: value}, load_transitions)


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    """One valid file of each kind (an MDP, demonstrations, transitions, a posterior)."""
    import valuewalk as vw
    from valuewalk.core.results import inference_data, save_posterior
    from valuewalk.data.demonstrations import save_demonstrations
    from valuewalk.tabular.mdp.io import save_mdp

    folder = tmp_path_factory.mktemp("valid")
    mdp, reward = vw.tabular.gridworld(2)
    save_mdp(folder / "mdp.npz", mdp, reward)
    save_demonstrations(folder / "demos.npz", vw.tabular.boltzmann_demonstrations(
        mdp, reward, num_pairs=10))
    np.savez(folder / "transitions.npz", **valid_transitions())
    posterior = inference_data({"reward": np.zeros((2, 5, 4))}, {"reward": ["state"]},
                               sample_stats=None, method="valuewalk", configs={}, seed=0,
                               warmup_seconds=0.0, draw_seconds=0.0)
    save_posterior(folder / "posterior.nc", posterior)
    return folder


READERS = {"mdp.npz": load_mdp, "demos.npz": load_demonstrations,
           "transitions.npz": load_transitions, "posterior.nc": load_posterior}


@FUZZ
@given(st.sampled_from(sorted(READERS)), st.floats(0.0, 0.99), st.booleans())
def test_truncated_or_corrupted_files(valid_files, name, fraction, corrupt):
    """Each valid file cut at a random point, or with a run of its bytes overwritten."""
    content = (valid_files / name).read_bytes()
    cut = int(len(content) * fraction)
    if corrupt:
        content = content[:cut] + bytes(reversed(content[cut:cut + 64])) + content[cut + 64:]
    else:
        content = content[:cut]
    assert_reader_on_bytes(name, content)


def test_the_valid_files_are_read(valid_files):
    """The positive control: the files the fuzzing damages are read without error."""
    for name, read in READERS.items():
        read(valid_files / name)


@FUZZ
@given(st.sampled_from(sorted(READERS)), st.binary(max_size=300))
def test_foreign_bytes(name, content):
    assert_reader_on_bytes(name, content)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.dictionaries(st.sampled_from(("metadata.json", "data/main_data.hdf5", "README")),
                       st.binary(max_size=200), max_size=3))
def test_minari_reader_on_random_dataset_directories(files):
    """A directory read as a Minari dataset, holding random files where Minari's would be."""
    with tempfile.TemporaryDirectory() as folder:
        for name, content in files.items():
            path = pathlib.Path(folder) / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        assert_reads_or_one_line_error(load_transitions, folder)


def test_negative_control_a_naive_reader_is_caught():
    """The same fuzzing catches a reader that does not validate (np.load and indexing)."""

    def naive(path):
        with np.load(path) as data:
            if data["states"].shape != data["actions"].shape:
                raise InputError("states and actions differ in length")

    @FUZZ
    @given(archives(("states", "actions")))
    def probe(contents):
        assert_readers_on_archive(contents, naive)

    with pytest.raises(BaseException) as caught:  # noqa: B017 (hypothesis groups the errors)
        probe()
    assert "KeyError" in repr(caught.value) or "KeyError" in str(caught.getrepr())
