"""The Model protocol and the sampler registry: a toy model with its data as an argument and a
toy sampler registered from outside the library run through ``infer`` (no other file touched),
against the closed-form posterior; equal models on data of one shape compile once."""

import functools
import os
from dataclasses import asdict, dataclass
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compilations import compilations

from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels import KERNELS, Kernel, register_kernel
from valuewalk.core.model import MAX_JITTED_FUNCTIONS, bounded_jit, jit_with
from valuewalk.core.sampling import infer


@dataclass(frozen=True)
class GaussianMeanModel:
    """Unknown mean ``mu [D]`` of unit-variance data, prior N(0, prior_sd^2): the data are
    ``{"observations": [N, D]}``, an argument."""

    prior_sd: float = 10.0
    monitored: str = "mean"

    def logdensity(self, position, data):
        observations = data["observations"]
        return (-0.5 * jnp.sum((observations - position) ** 2)
                - 0.5 * jnp.sum(position ** 2) / self.prior_sd ** 2)

    def values(self, position, data):
        return {"mean": position, "squared": position ** 2}

    def kernel_options(self, data):
        return {}


class WalkState(NamedTuple):
    position: jax.Array
    logdensity: jax.Array


class WalkInfo(NamedTuple):
    acceptance_rate: jax.Array


@dataclass(frozen=True)
class ToyWalkConfig:
    """Random-walk Metropolis with a fixed step: a sampler the library does not ship."""

    name: ClassVar[str] = "toy-walk"
    step_size: float = 0.15

    def build(self, logdensity_fn, **options) -> Kernel:
        def init(position, key):
            return WalkState(position, logdensity_fn(position))

        def step(key, state, parameters):
            move_key, accept_key = jax.random.split(key)
            proposal = state.position + parameters * jax.random.normal(
                move_key, state.position.shape)
            proposed = logdensity_fn(proposal)
            ratio = jnp.exp(jnp.minimum(proposed - state.logdensity, 0.0))
            accept = jax.random.uniform(accept_key) < ratio
            new = WalkState(jnp.where(accept, proposal, state.position),
                            jnp.where(accept, proposed, state.logdensity))
            return new, WalkInfo(ratio)

        return Kernel(name=self.name, settings=asdict(self), init=init, step=step,
                      position=lambda state: state.position, warmup=None,
                      default_parameters=lambda position: jnp.asarray(self.step_size))


@pytest.fixture
def toy_walk():
    register_kernel(ToyWalkConfig)
    yield ToyWalkConfig()
    del KERNELS[ToyWalkConfig.name]


def _data(seed, count=40):
    rng = np.random.default_rng(seed)
    return {"observations": jnp.asarray(rng.normal(loc=[1.0, -2.0], size=(count, 2)))}


def test_a_registered_toy_sampler_draws_a_toy_models_closed_form_posterior(toy_walk):
    model, data = GaussianMeanModel(), _data(0)
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=4000, progress=False)
    sampled = infer(model, data, np.zeros((4, 2)), toy_walk, chains, fingerprint="toy",
                    derived=("squared",))
    observations = np.asarray(data["observations"])
    precision = observations.shape[0] + 1 / model.prior_sd ** 2
    mean, sd = observations.sum(axis=0) / precision, precision ** -0.5
    draws = sampled.run.draws["position"].reshape(-1, 2)
    assert sampled.kernel.name == "toy-walk"
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=5 * sd / np.sqrt(2000))
    np.testing.assert_allclose(draws.std(axis=0), sd, rtol=0.15)
    np.testing.assert_allclose(sampled.values["squared"], sampled.run.draws["position"] ** 2)
    # negative control: the posterior of other data is not this one
    other = np.asarray(_data(1)["observations"]).sum(axis=0) / precision
    assert np.max(np.abs(draws.mean(axis=0) - other)) > 10 * sd / np.sqrt(2000)


def test_equal_models_on_data_of_one_shape_compile_once(toy_walk):
    chains = ChainConfig(num_chains=2, num_warmup=20, num_samples=30, progress=False)
    infer(GaussianMeanModel(), _data(0), np.zeros((2, 2)), toy_walk, chains, "a")
    with compilations() as count:
        second = infer(GaussianMeanModel(), _data(1), np.zeros((2, 2)), toy_walk, chains, "b")
        assert count() == 0
    with compilations() as count:  # another prior: another model, other programs
        infer(GaussianMeanModel(prior_sd=1.0), _data(1), np.zeros((2, 2)), toy_walk, chains,
              "c")
        assert count() > 0
    assert second.run.draws["position"].shape == (2, 30, 2)


def _scaled(x, *, scale):
    return x * scale + 1.0


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="counts Linux memory maps")
def test_jitted_functions_are_bounded_so_a_long_process_does_not_run_out_of_memory_maps():
    """Every compiled program holds memory maps until it is dropped; ``jit_with`` keeps the
    most recent ``MAX_JITTED_FUNCTIONS`` functions, so a process that compiles for model after
    model (a test suite, a sweep) stays far from the kernel's limit (65,530 maps). Checked on
    a bound of 8 (``bounded_jit``, which makes ``jit_with``). Negative control: the same
    programs kept alive (as a cache without a bound would) keep their maps."""
    bound = 8
    bounded = bounded_jit(bound)

    def maps():
        with open("/proc/self/maps") as lines:
            return sum(1 for _ in lines)

    x = jnp.arange(3.0)
    assert jit_with.cache_info().maxsize == MAX_JITTED_FUNCTIONS
    for scale in range(bound):  # fill the bound
        bounded(_scaled, scale=float(scale))(x).block_until_ready()
    before = maps()
    for scale in range(bound, 3 * bound):
        bounded(_scaled, scale=float(scale))(x).block_until_ready()
    grown_bounded = maps() - before
    kept = []
    before = maps()
    for scale in range(3 * bound, 5 * bound):
        function = jax.jit(functools.partial(_scaled, scale=float(scale)))
        function(x).block_until_ready()
        kept.append(function)
    grown_unbounded = maps() - before
    assert grown_unbounded >= 2 * bound  # the check can fail: each program holds maps
    assert grown_bounded < grown_unbounded / 4, (grown_bounded, grown_unbounded)
