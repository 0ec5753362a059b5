"""Force CPU and float64, fixed seeds; one compilation cache per test run; helpers to build
random MDPs."""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# One CPU device, here and in the CLI subprocesses (whose entry would make one per core, as two
# xdist workers already use both): tests/core/test_devices.py runs chains over two.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import numpy as np
import pytest

import valuewalk as vw
from valuewalk.tabular.mdp import TabularMDP

vw.enable_x64()

# Many tests compile the same programs: the same sampler on the same 3 x 3 gridworld, in this
# process, in the other xdist worker, or in a CLI subprocess. JAX's persistent compilation cache
# lets them compile once. The controller makes one fresh directory per run, before it starts the
# workers, which inherit it through the environment, as the CLI subprocesses do; so a run's
# timings never depend on an earlier run. A size limit turns on the cache's file lock (filelock),
# so no process reads a half-written entry. Programs that compile in under 0.5 s are not kept:
# with them (a few hundred small eager operations a process, about 60 ms each) the suite was
# slower, since every write with a size limit scans the whole directory.
CACHE_VARIABLES = {"JAX_COMPILATION_CACHE_MAX_SIZE": str(2 * 1024**3),
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.5"}


def pytest_configure(config):
    if hasattr(config, "workerinput") or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return  # a worker (it inherited the controller's cache) or a cache the user chose
    config.compilation_cache = tempfile.mkdtemp(prefix="valuewalk-tests-jax-cache-")
    os.environ.update(CACHE_VARIABLES, JAX_COMPILATION_CACHE_DIR=config.compilation_cache)
    import jax  # this process imported JAX above: tell its config too (no -n: it runs the tests)

    jax.config.update("jax_compilation_cache_dir", config.compilation_cache)
    jax.config.update("jax_compilation_cache_max_size",
                      int(CACHE_VARIABLES["JAX_COMPILATION_CACHE_MAX_SIZE"]))
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(CACHE_VARIABLES["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


def pytest_unconfigure(config):
    if getattr(config, "compilation_cache", None):
        shutil.rmtree(config.compilation_cache, ignore_errors=True)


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
    from valuewalk.continuous.experts import generate_demonstrations

    return generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0,
                                                 progress=False)


@pytest.fixture(scope="session")
def cartpole_file(tmp_path_factory):
    """A 110-episode CartPole demonstrations file written by ``valuewalk demos generate``."""
    from valuewalk.cli import main

    path = tmp_path_factory.mktemp("demos") / "cartpole.npz"
    assert main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "110",
                 "--out", str(path), "--no-progress"]) == 0
    return path
