"""Transitions datasets: splits, validation with one-line errors, round trips."""


import numpy as np
import pytest
from problems import tiny_transitions

from valuewalk.core.errors import InputError
from valuewalk.data.transitions import (
    KEYS,
    Transitions,
    load_transitions,
    paper_splits,
    save_transitions,
    training_and_test,
)


def test_splits_hold_out_the_last_100_and_deal_five(rng):
    episodes = 110
    data = Transitions(rng.normal(size=(episodes * 2, 2)), np.zeros(episodes * 2, int),
                       rng.normal(size=(episodes * 2, 2)), np.tile([False, True], episodes),
                       np.zeros(episodes * 2, bool), np.repeat(np.arange(episodes), 2),
                       np.arange(episodes, dtype=float))
    test, splits = paper_splits(data)
    np.testing.assert_array_equal(test, np.arange(10, 110))
    assert [len(s) for s in splits] == [2, 2, 2, 2, 2]
    train, held_out = training_and_test(data, 1, 3)
    assert train.num_episodes == 1 and held_out.num_episodes == 100
    np.testing.assert_array_equal(train.returns, [6.0])
    with pytest.raises(InputError, match="^trajectories must lie in") as raised:
        training_and_test(data, 3, 0)
    assert raised.value.field == "trajectories"  # the command line shows its flag instead


BAD = {
    "nan": (lambda a: a["observations"].__setitem__((0, 0), np.nan), "NaN"),
    "shape": (lambda a: a.update(next_observations=a["next_observations"][:, :1]),
              "next_observations has shape"),
    "actions float": (lambda a: a.update(actions=a["actions"] + 0.5), "integers"),
    "negative action": (lambda a: a["actions"].__setitem__(0, -1), "non-negative"),
    "both flags": (lambda a: a["truncated"].__setitem__(5, True), "both terminated"),
    "episode order": (lambda a: a.update(episode=a["episode"][::-1].copy()), "contiguous"),
    "returns": (lambda a: a.update(returns=np.zeros(5)), "returns has 5 entries"),
    "missing key": (lambda a: a.pop("terminated"), r"lacks key\(s\) terminated"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_demonstration_files_give_one_line_errors(tmp_path, rng, case):
    data = tiny_transitions(rng)
    arrays = {key: np.array(getattr(data, key)) for key in KEYS}
    change, message = BAD[case]
    change(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=message):
        load_transitions(path)


def test_save_and_load_round_trip(tmp_path, cartpole):
    save_transitions(tmp_path / "d.npz", cartpole)
    loaded = load_transitions(tmp_path / "d.npz")
    for key in KEYS:
        np.testing.assert_array_equal(getattr(loaded, key), getattr(cartpole, key))
