"""The one sampling path: the kernel comes from the sampler config's type, the per-draw values
are those of each draw, and the monitored values are what the convergence rule reads."""

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import build_kernel, kernel_for
from valuewalk.core.kernels.mams import MAMSConfig
from valuewalk.core.kernels.mclmc import MCLMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.sampling import infer


def gaussian(x):
    return -0.5 * jnp.sum((x / jnp.array([1.0, 2.0])) ** 2)


CHAINS = ChainConfig(num_chains=2, num_warmup=50, num_samples=40, seed=4, progress=False)


@pytest.mark.parametrize("config, name", [(NUTSConfig(), "nuts"), (MAMSConfig(), "mams"),
                                          (MCLMCConfig(), "mclmc")])
def test_the_kernel_is_the_one_its_config_type_names(config, name):
    kernel = kernel_for(config, gaussian)
    assert kernel.name == name
    assert kernel.settings.items() >= vars(config).items()


def test_a_model_kernel_passes_through_and_other_objects_are_refused():
    kernel = build_kernel("nuts", gaussian)
    assert kernel_for(kernel, None) is kernel
    with pytest.raises(InputError, match="no sampler takes a dict"):
        kernel_for({"step_size": 0.1}, gaussian)


@dataclass(frozen=True)
class GaussianModel:
    """The test's Gaussian as a model: its values the first coordinate squared (monitored) and
    the sum."""

    monitored: str = "first_squared"

    def logdensity(self, position, data):
        return gaussian(position)

    def values(self, position, data):
        return {"first_squared": position[:1] ** 2, "total": jnp.sum(position)}

    def kernel_options(self, data):
        return {}


def test_infer_draws_as_the_driver_does_and_computes_each_draws_values():
    """The same draws as the driver run by hand on the same kernel; the monitored and derived
    values are the functions of each draw."""
    initial = np.array([[0.5, -0.5], [-1.0, 1.0]])
    sampled = infer(GaussianModel(), (), initial, NUTSConfig(), CHAINS, "gaussian",
                    derived=("total",))
    by_hand = run_chains(build_kernel("nuts", gaussian, NUTSConfig()), initial, CHAINS,
                         fingerprint="gaussian")
    positions = sampled.run.draws["position"]
    np.testing.assert_array_equal(positions, by_hand.draws["position"])
    np.testing.assert_allclose(sampled.run.monitored, positions[..., :1] ** 2)
    np.testing.assert_allclose(sampled.values["total"], positions.sum(-1))
    assert sampled.values["total"].shape == (2, 40)
    assert sampled.kernel.name == "nuts"
