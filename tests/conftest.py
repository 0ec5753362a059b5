"""Force CPU and float64, fixed seeds; helpers to build random MDPs."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import valuewalk as vw
from valuewalk.tabular.mdp import TabularMDP

vw.enable_x64()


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


@pytest.fixture(scope="session")
def cartpole():
    """3 CartPole episodes of the Boltzmann-rational scripted expert (no extra epsilon)."""
    from valuewalk.continuous.experts import generate_demonstrations, transitions_of

    return transitions_of(generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0,
                                                 progress=False))


@pytest.fixture(scope="session")
def cartpole_file(tmp_path_factory):
    """A 110-episode CartPole demonstrations file written by ``valuewalk demos generate``."""
    from valuewalk.cli import main

    path = tmp_path_factory.mktemp("demos") / "cartpole.npz"
    assert main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "110",
                 "--out", str(path), "--no-progress"]) == 0
    return path
