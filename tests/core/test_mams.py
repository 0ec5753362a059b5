"""The MAMS kernel (BlackJAX's adjusted MCLMC) through the driver, on a known Gaussian."""

import arviz as az
import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.mams import MAMSConfig

SCALES = np.linspace(0.5, 5.0, 8)


def _gap(draws, scales):
    data = az.convert_to_dataset({"x": draws})
    mean_gap = np.abs(draws.mean((0, 1))) / az.mcse(data, method="mean")["x"].values
    sd_gap = np.abs(draws.std((0, 1)) - scales) / az.mcse(data, method="sd")["x"].values
    return float(max(mean_gap.max(), sd_gap.max()))


def test_mams_samples_an_anisotropic_gaussian_and_resumes(tmp_path):
    kernel = build_kernel("mams", lambda x: -0.5 * jnp.sum((x / SCALES) ** 2),
                          MAMSConfig(target_num_integration_steps=8.0))
    chains = ChainConfig(num_chains=4, num_warmup=400, num_samples=1500, seed=1,
                         progress=False)
    run = run_chains(kernel, np.full((4, 8), 0.1), chains)
    draws = run.draws["position"]
    assert _gap(draws, SCALES) < 4
    assert _gap(draws, SCALES * 1.3) > 8  # negative control: the wrong scales are told apart
    assert 0.6 < float(run.draws["acceptance_rate"].mean()) <= 1
    assert set(run.draws) >= {"n_steps", "diverging", "acceptance_rate", "energy", "lp"}
    # interrupted and resumed: bit-identical to the straight run
    path = tmp_path / "mams.ckpt.npz"
    short = ChainConfig(num_chains=4, num_warmup=50, num_samples=300, seed=2, progress=False)
    straight = run_chains(kernel, np.full((4, 8), 0.1), short)
    run_chains(kernel, np.full((4, 8), 0.1), ChainConfig(num_chains=4, num_warmup=50,
                                                          num_samples=100, seed=2,
                                                          progress=False),
               checkpoint_path=path, fingerprint="g")
    resumed = run_chains(kernel, np.full((4, 8), 0.1), short, checkpoint_path=path,
                         fingerprint="g")
    np.testing.assert_array_equal(straight.draws["position"], resumed.draws["position"])


@pytest.mark.parametrize("settings, message", [
    ({"target_acceptance_rate": 1.0}, "acceptance"),
    ({"target_num_integration_steps": 1.0}, "integration steps")])
def test_mams_refuses_bad_settings(settings, message):
    with pytest.raises(InputError, match=message):
        MAMSConfig(**settings)
