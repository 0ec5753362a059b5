"""Elliptical slice sampling of the exact reward posterior, in reward space.

The target is the exact posterior ``p(R | D) ~ N(R; m, s^2 I) prod_n softmax(alpha Q*_R(s_n,
.))[a_n]``: the one PolicyWalk, PolicyWalk-HMC and ValueWalk's hard policy with the Jacobian
sample. In reward space it is continuous (``Q*_R`` is continuous and piecewise linear in ``R``),
so an elliptical slice move (Murray, Adams and MacKay, AISTATS 2010) applies as it is: a draw
picks an ellipse through the current reward and a draw of a Gaussian reference, a slice level
under the current likelihood, and shrinks a bracket of angles until a point on the ellipse lies
above the level. No step size and no gradient: the greedy-policy boundaries that hold NUTS's
step size in value space only shrink the bracket. A draw costs one ``Q*_R`` solve per angle
tried (``sample_stats["evaluations"]``), each by policy iteration on the MDP's successor lists
from the MAP's greedy policy (:func:`valuewalk.tabular.inference.policywalk_hmc.optimal_q_of`).

The ellipses are drawn from a Gaussian reference, by default the Laplace fit at the MAP's
reward (:class:`EllipticalSliceConfig`), and the move's likelihood is the posterior over that
reference, so the draws follow the posterior whatever the reference; only the ``normal`` prior
(``ModelConfig(prior="normal")``, no custom log prior) is taken, for the ``prior`` reference
and to keep the Laplace fit's tails no lighter than the prior's. The model is
:class:`~valuewalk.tabular.inference.policywalk_hmc.PolicyWalkHMCModel` (the reward-space
posterior, its
MDP and counts data of the compiled programs); the move is BlackJAX's
(``blackjax.elliptical_slice``).

Measured (``benchmarks/elliptical_slice.py``, RESULTS.md section "elliptical slice"): it does
not converge where the exact value-space sampler does, at 144 states not even with the mean
and covariance of converged exact draws as its reference (the posterior is far from Gaussian
in reward space); it is a sampler to compare against, not one ``--method auto`` picks.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import Kernel
from valuewalk.core.model import jit_with
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import infer
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.policywalk_hmc import (
    prepare_reward_space,
    reward_space_inference_data,
)
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.model import (
    ModelConfig,
    fingerprint,
)

__all__ = ["SEQUENTIAL_CHAINS_FROM_STATES", "REFERENCES", "EllipticalSliceConfig",
           "EllipticalSliceInfo", "laplace_reference", "sample_elliptical_slice"]

# chains one after the other from this many states: under vmap every chain waits for the one
# whose bracket shrinks longest, and each shrink is a policy iteration
SEQUENTIAL_CHAINS_FROM_STATES = 64


class EllipticalSliceInfo(NamedTuple):
    """Recorded at every draw: the likelihood evaluations (angles tried) it took."""

    evaluations: jax.Array


REFERENCES = ("laplace", "prior")


@dataclass(frozen=True)
class EllipticalSliceConfig:
    """Elliptical slice sampling. A model's own sampler: :meth:`kernel_on` builds its kernel on
    the model inside the compiled programs (:class:`~valuewalk.core.model.KernelOf`).

    Attributes
    ----------
    reference : the Gaussian the ellipses are drawn from: ``laplace`` (at the MAP's reward,
        the precision of the log posterior there, raised to the prior's where lower) or
        ``prior`` (the normal prior itself). Either leaves the posterior invariant; the
        nearer the reference to the posterior, the longer the moves.
    inflation : the Laplace reference's sd times this (heavier tails than the posterior's
        would otherwise hold a chain that starts far out).
    """

    name: ClassVar[str] = "elliptical-slice"
    reference: str = "laplace"
    inflation: float = 1.5

    def kernel_on(self, model, data) -> Kernel:
        """The move on ``model`` (any model over a flat position whose data hold the reference
        Gaussian, ``reference_mean [D]`` and its Cholesky factor ``reference_factor [D, D]``):
        BlackJAX's elliptical slice step with that Gaussian as the reference and
        ``model.logdensity`` over it as the likelihood, so its draws follow
        ``model.logdensity`` whatever the reference. No warmup: the driver discards its warmup
        draws."""
        import blackjax

        mean, factor = data["reference_mean"], data["reference_factor"]

        def log_likelihood(position):  # the target over the reference Gaussian
            whitened = jax.scipy.linalg.solve_triangular(factor, position - mean, lower=True)
            return model.logdensity(position, data) + 0.5 * jnp.sum(whitened ** 2)

        algorithm = blackjax.elliptical_slice(log_likelihood, mean=mean,
                                              cov=factor @ factor.T)

        def step(rng_key, state, parameters):
            state, info = algorithm.step(rng_key, state)
            return state, EllipticalSliceInfo(jnp.asarray(info.subiter, jnp.int32))

        return Kernel(
            name=self.name, settings={"reference": self.reference, "inflation": self.inflation},
            init=lambda position, rng_key=None: algorithm.init(position),
            step=step, position=lambda state: state.position, warmup=None,
            default_parameters=lambda position: jnp.zeros(()),
            chain_map="sequential" if mean.shape[0] >= SEQUENTIAL_CHAINS_FROM_STATES else "vmap")


def _logdensity_hessian(position, data, *, model):
    return jax.hessian(lambda flat: model.logdensity(flat, data))(position)


def laplace_reference(model, data, mode: np.ndarray, min_precision: float,
                      inflation: float) -> tuple[np.ndarray, np.ndarray]:
    """``(mean [D], factor [D, D])``: the Gaussian at ``mode`` whose precision is
    ``-hess model.logdensity(., data)`` there (eigenvalues raised to ``min_precision``), its sd
    times ``inflation``. The Hessian is one compiled program per model and shape, the data an
    argument."""
    hessian = np.asarray(jit_with(_logdensity_hessian, model=model)(jnp.asarray(mode), data))
    eigenvalues, vectors = np.linalg.eigh(-(hessian + hessian.T) / 2)
    eigenvalues = np.maximum(eigenvalues, min_precision)
    covariance = (vectors / eigenvalues) @ vectors.T * inflation ** 2
    return np.asarray(mode), np.linalg.cholesky(covariance)


def sample_elliptical_slice(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    chains: ChainConfig = ChainConfig(),
    config: EllipticalSliceConfig = EllipticalSliceConfig(),
    checkpoint_path: str | os.PathLike | None = None,
    reference_gaussian: tuple[np.ndarray, np.ndarray] | None = None,
) -> az.InferenceData:
    """Elliptical slice draws of the exact reward posterior, as an InferenceData: the layout of
    :func:`valuewalk.tabular.inference.policywalk_hmc.sample_policywalk_hmc` (``reward``, ``q`` =
    Q*_R),
    with ``sample_stats["evaluations"]``, the likelihood evaluations of each draw. The chains
    start at draws of the reference Gaussian; ``chains.num_warmup`` draws are discarded.
    ``reference_gaussian`` = ``(mean [D], factor [D, D])`` (``factor`` lower-triangular, ``D``
    the flat reward's size) replaces ``config.reference``'s Gaussian: a reference fitted
    elsewhere, such as the moments of converged draws (``benchmarks/elliptical_slice.py``'s
    ``elliptical:fitted`` row)."""
    require_x64()
    if config.reference not in REFERENCES:
        raise InputError(f"reference must be one of {', '.join(REFERENCES)}, got "
                         f"{config.reference!r}", field="reference")
    if not (np.isfinite(config.inflation) and config.inflation > 0):
        raise InputError(f"inflation must be positive and finite, got {config.inflation}",
                         field="inflation")
    if model.prior != "normal":
        raise InputError(f"elliptical slice sampling takes the normal prior as its reference; "
                         f"got prior {model.prior!r}", field="prior")
    start = time.perf_counter()
    reward0, reward_model, data = prepare_reward_space(mdp, demos, model)
    size = reward0.size
    if reference_gaussian is not None:
        mean, factor = (np.asarray(a, np.float64) for a in reference_gaussian)
        if mean.shape != (size,) or factor.shape != (size, size):
            raise InputError(f"the reference Gaussian must be a mean [{size}] and a factor "
                             f"[{size}, {size}], got {mean.shape} and {factor.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(factor))):
            raise InputError("the reference Gaussian holds NaN or infinite values")
    elif config.reference == "prior":
        mean, factor = np.full(size, model.prior_mean), model.prior_std * np.eye(size)
    else:
        mean, factor = laplace_reference(reward_model, data, reward0.ravel(),
                                         model.prior_std ** -2, config.inflation)
    data["reference_mean"], data["reference_factor"] = jnp.asarray(mean), jnp.asarray(factor)
    rng = np.random.default_rng(chains.seed)
    # the chains start at draws of the reference Gaussian
    initial = np.asarray(data["reference_mean"])[None] + rng.normal(
        size=(chains.num_chains, reward0.size)) @ np.asarray(data["reference_factor"]).T
    setup_seconds = time.perf_counter() - start
    sampled = infer(reward_model, data, initial, config, chains,
                    fingerprint(mdp, demos, model, None, config.name, config.reference,
                                config.inflation, mean, factor),
                    checkpoint_path, derived=("q_values",))
    return reward_space_inference_data(sampled, mdp, demos, model, reward0.shape, config.name,
                                       {"model": model, "chains": chains}, chains.seed,
                                       setup_seconds)
