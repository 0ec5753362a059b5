"""Force CPU and float64, fixed seeds; helpers to build random MDPs."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import valuewalk  # noqa: F401  (enables float64)
from valuewalk.mdp import TabularMDP


def random_mdp(rng, num_states, num_actions, discount=0.9, num_terminal=0, sparsity=0.0):
    transitions = rng.dirichlet(np.ones(num_states), size=(num_states, num_actions))
    if sparsity:
        transitions = np.where(rng.uniform(size=transitions.shape) < sparsity, 0.0, transitions)
        transitions[..., 0] += 1e-3
        transitions /= transitions.sum(axis=2, keepdims=True)
    terminal = np.zeros(num_states, dtype=bool)
    terminal[num_states - num_terminal:] = True
    return TabularMDP(transitions, discount, terminal)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
