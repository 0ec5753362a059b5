"""Unadjusted MCLMC (BlackJAX) through the driver, on a known Gaussian: small bias, and a
large energy error that must show up as bias (the negative control)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from problems import gaussian_gap

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.mclmc import MCLMCConfig, MCLMCParameters

SCALES = np.linspace(0.5, 5.0, 8)


def logdensity(x):
    return -0.5 * jnp.sum((x / SCALES) ** 2)


def test_mclmc_samples_an_anisotropic_gaussian_with_small_bias():
    chains = ChainConfig(num_chains=4, num_warmup=100, num_samples=600, seed=1, progress=False)
    run = run_chains(build_kernel("mclmc", logdensity, MCLMCConfig()), np.full((4, 8), 0.1),
                     chains)
    assert gaussian_gap(run.draws["position"], SCALES) < 4
    assert gaussian_gap(run.draws["position"], SCALES * 1.3) > 8  # the test can tell scales apart
    assert set(run.draws) >= {"n_steps", "energy_variance", "diverging", "lp", "step_size"}
    # the tuner reached about the energy error it aims at
    assert 1e-5 < float(np.median(run.draws["energy_variance"])) < 5e-3


def test_a_step_far_too_large_is_biased():
    """Negative control: without the Metropolis correction a large step changes the law."""
    import jax

    kernel = build_kernel("mclmc", logdensity, MCLMCConfig())
    # energy error variance about 0.2 per dimension, 400x what the tuner aims at
    parameters = MCLMCParameters(jnp.asarray(4.0), jnp.asarray(8.0), jnp.ones(8))

    def chain(key):
        def one(state, step_key):
            state, _ = kernel.step(step_key, state, parameters)
            return state, kernel.position(state)

        init_key, steps_key = jax.random.split(key)
        initial = kernel.init(jnp.full(8, 0.1), init_key)
        return jax.lax.scan(one, initial, jax.random.split(steps_key, 1500))[1]

    draws = np.asarray(jax.jit(jax.vmap(chain))(jax.random.split(jax.random.key(2), 4)))
    assert gaussian_gap(draws[:, 100:], SCALES) > 8


# make test-slow; fast: the driver's resume of NUTS (test_driver.py) and of MAMS, whose
# checkpoint holds the same MCLMC-family state and tuning (test_mams.py)
@pytest.mark.slow
def test_mclmc_resumes_bit_identically(tmp_path):
    kernel = build_kernel("mclmc", logdensity, MCLMCConfig(tuning_steps_per_warmup=4))
    path = tmp_path / "mclmc.ckpt.npz"
    # one chunk size for all three runs: one compiled chunk, and a resume across chunks
    short = ChainConfig(num_chains=2, num_warmup=20, num_samples=60, seed=2, progress=False,
                        chunk_size=30)
    straight = run_chains(kernel, np.full((2, 8), 0.1), short)
    run_chains(kernel, np.full((2, 8), 0.1), dataclasses.replace(short, num_samples=30),
               checkpoint_path=path, fingerprint="g")
    resumed = run_chains(kernel, np.full((2, 8), 0.1), short, checkpoint_path=path,
                         fingerprint="g")
    np.testing.assert_array_equal(straight.draws["position"], resumed.draws["position"])


@pytest.mark.parametrize("settings", [{"desired_energy_variance": 0.0},
                                      {"tuning_steps_per_warmup": 0}])
def test_mclmc_refuses_bad_settings(settings):
    with pytest.raises(InputError, match="MCLMC"):
        MCLMCConfig(**settings)


# make test-slow; fast: test_control_run_on_unadjusted_mclmc (the same run through the CLI)
@pytest.mark.slow
def test_continuous_valuewalk_runs_on_mclmc():
    import dataclasses

    from problems import tiny_transitions

    from valuewalk.continuous.config import ContinuousConfig
    from valuewalk.continuous.valuewalk import sample_continuous

    data = tiny_transitions(np.random.default_rng(0))
    config = dataclasses.replace(ContinuousConfig(hidden_sizes=(3,)), map_steps=50)
    posterior, _ = sample_continuous(
        data, 3, config, ChainConfig(num_chains=2, num_warmup=10, num_samples=20,
                                     progress=False), MCLMCConfig(tuning_steps_per_warmup=4))
    assert posterior.posterior.attrs["sampler"] == "mclmc"
    assert posterior.posterior["reward"].shape[:2] == (2, 20)
    assert np.all(np.isfinite(posterior.posterior["reward"].values))
    assert "energy_variance" in posterior.sample_stats
