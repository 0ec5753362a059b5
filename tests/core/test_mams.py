"""The MAMS kernel (BlackJAX's adjusted MCLMC) through the driver, on a known Gaussian."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from problems import gaussian_gap

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.mams import MAMSConfig

SCALES = np.linspace(0.5, 5.0, 8)


def _kernel():
    return build_kernel("mams", lambda x: -0.5 * jnp.sum((x / SCALES) ** 2),
                        MAMSConfig(target_num_integration_steps=8.0))


@pytest.mark.slow
def test_mams_samples_an_anisotropic_gaussian():
    """Means and sds within 4 MCSEs (make test-slow); the wrong scales are told apart."""
    chains = ChainConfig(num_chains=4, num_warmup=200, num_samples=800, seed=1,
                         progress=False)
    run = run_chains(_kernel(), np.full((4, 8), 0.1), chains)
    draws = run.draws["position"]
    assert gaussian_gap(draws, SCALES) < 4
    assert gaussian_gap(draws, SCALES * 1.3) > 8  # negative control
    assert 0.6 < float(run.draws["acceptance_rate"].mean()) <= 1


def test_mams_records_its_statistics_and_resumes_bit_identically(tmp_path):
    kernel = _kernel()
    path = tmp_path / "mams.ckpt.npz"
    # one chunk size for all three runs: one compiled chunk, and a resume across chunks
    short = ChainConfig(num_chains=2, num_warmup=20, num_samples=200, seed=2, progress=False,
                        chunk_size=100)
    straight = run_chains(kernel, np.full((2, 8), 0.1), short)
    assert set(straight.draws) >= {"n_steps", "diverging", "acceptance_rate", "energy", "lp"}
    run_chains(kernel, np.full((2, 8), 0.1), dataclasses.replace(short, num_samples=100),
               checkpoint_path=path, fingerprint="g")
    resumed = run_chains(kernel, np.full((2, 8), 0.1), short, checkpoint_path=path,
                         fingerprint="g")
    np.testing.assert_array_equal(straight.draws["position"], resumed.draws["position"])


@pytest.mark.slow  # make test-slow; fast: MAMS's own tests here, continuous ValueWalk on NUTS
def test_continuous_valuewalk_runs_on_mams():
    import dataclasses

    from problems import tiny_transitions

    from valuewalk.continuous.config import ContinuousConfig
    from valuewalk.continuous.valuewalk import sample_continuous

    data = tiny_transitions(np.random.default_rng(0))
    config = dataclasses.replace(ContinuousConfig(hidden_sizes=(3,)), map_steps=50)
    posterior, _ = sample_continuous(
        data, 3, config, ChainConfig(num_chains=2, num_warmup=30, num_samples=20,
                                     progress=False), MAMSConfig(target_num_integration_steps=4))
    assert posterior.posterior.attrs["sampler"] == "mams"
    assert "mams" in posterior.posterior.attrs["configuration"]
    assert posterior.posterior["reward"].shape[:2] == (2, 20)
    assert np.all(np.isfinite(posterior.posterior["reward"].values))


@pytest.mark.parametrize("settings, message", [
    ({"target_acceptance_rate": 1.0}, "acceptance"),
    ({"target_num_integration_steps": 1.0}, "integration steps")])
def test_mams_refuses_bad_settings(settings, message):
    with pytest.raises(InputError, match=message):
        MAMSConfig(**settings)
