"""The NUTS driver: a Gaussian check, Metropolis correction, checkpoints and resume."""

import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.errors import InputError
from valuewalk.inference import SamplerConfig, run_nuts

SCALES = jnp.array([1.0, 3.0, 0.3])


def gaussian(x):
    return -0.5 * jnp.sum((x / SCALES) ** 2)


def config(**kwargs):
    base = dict(num_chains=2, num_warmup=200, num_samples=300, seed=0, progress=False,
                chunk_size=100)
    base.update(kwargs)
    return SamplerConfig(**base)


def test_gaussian_moments_within_monte_carlo_error():
    run = run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=1500))
    draws = run.positions.reshape(-1, 3)
    # sd / sqrt(n) with a generous ESS discount of 2 for NUTS autocorrelation
    mcse = np.asarray(SCALES) / np.sqrt(draws.shape[0] / 2)
    assert np.all(np.abs(draws.mean(0)) < 4 * mcse)
    assert np.all(np.abs(draws.std(0) / np.asarray(SCALES) - 1) < 0.1)
    assert run.stats["diverging"].sum() == 0


def test_metropolis_correction_targets_guide_times_correction():
    """NUTS on N(0, 1) corrected by a tilt exp(x) must sample N(1, 1)."""
    run = run_nuts(lambda x: -0.5 * jnp.sum((x - 1) ** 2), np.zeros((2, 1)),
                   config(num_samples=3000),
                   guide_logdensity_fn=lambda x: -0.5 * jnp.sum(x**2),
                   log_correction_fn=lambda x: jnp.sum(x))
    draws = run.positions.ravel()
    assert abs(draws.mean() - 1.0) < 0.12
    assert abs(draws.std() - 1.0) < 0.1
    assert 0.2 < run.stats["correction_accepted"].mean() < 0.95


def test_resume_gives_the_same_draws(tmp_path):
    straight = run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=250))
    checkpoint = tmp_path / "ckpt.npz"
    first = run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=100),
                     checkpoint_path=checkpoint)
    assert checkpoint.exists()
    resumed = run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=250),
                       checkpoint_path=checkpoint)
    np.testing.assert_array_equal(first.positions, straight.positions[:, :100])
    np.testing.assert_array_equal(resumed.positions, straight.positions)
    np.testing.assert_array_equal(resumed.stats["tree_depth"], straight.stats["tree_depth"])


def test_checkpoint_from_other_settings_is_refused(tmp_path):
    checkpoint = tmp_path / "ckpt.npz"
    run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=10), checkpoint_path=checkpoint)
    with pytest.raises(InputError, match="other settings"):
        run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=10, seed=5),
                 checkpoint_path=checkpoint)


def test_checkpoint_of_another_target_is_refused(tmp_path):
    checkpoint = tmp_path / "ckpt.npz"
    run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=10), checkpoint_path=checkpoint,
             fingerprint="alpha=1")
    with pytest.raises(InputError, match="other settings"):
        run_nuts(gaussian, np.zeros((2, 3)), config(num_samples=10), checkpoint_path=checkpoint,
                 fingerprint="alpha=3")
