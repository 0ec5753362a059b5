"""Every tabular method behind one call, each writing the same posterior layout.

``METHODS`` is the registry that :func:`run_method` calls through and the CLI's ``--method``
choices and help read: name -> :class:`Method`. ``valuewalk`` (this package's sampler),
``valuewalk-dhmc`` (the same target by discontinuous HMC), ``policywalk``, ``policywalk-hmc``,
``elliptical-slice`` (reward-space samplers of the exact posterior), ``avril`` and
``mb-avril`` (variational baselines; their files hold draws from the Gaussian variational
posterior, so every downstream tool reads them alike). With empirical dynamics every method
plans in the estimated MDP; bayesian dynamics and state-action-state rewards are ValueWalk's
alone.
Adding a method is a function ``(mdp, demos, configs, log_prior, checkpoint_path) ->
InferenceData`` entered here as a :class:`Method` (``METHODS[name] = Method(...)``, from any
module, before the CLI's parser is built): ``valuewalk sample --method NAME`` then runs it, and
``--help`` lists it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.kernels.configs import DHMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.tabular.inference.avril import AvrilConfig, sample_avril
from valuewalk.tabular.inference.elliptical import sample_elliptical_slice
from valuewalk.tabular.inference.policywalk import PolicyWalkConfig, sample_policywalk
from valuewalk.tabular.inference.policywalk_hmc import sample_policywalk_hmc
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp.dynamics import DynamicsConfig, model_for
from valuewalk.tabular.model import ModelConfig

__all__ = [
    "AUTO", "MethodConfigs", "Method", "METHODS", "choose_method", "run_method", "sample_to_file",
]

AUTO = "auto"  # --method auto: the exact sampler chosen by size (choose_method)
# the largest MDP on which an exact sampler converged in the scaling table (benchmarks/
# RESULTS.md, "scaling": NUTS with refraction and discontinuous HMC at 144 states; every exact
# row at 576 and above NOT CONVERGED); auto says so above it
EXACT_CONVERGED_MAX_STATES = 144
LOGGER = logging.getLogger("valuewalk")


@dataclass(frozen=True)
class MethodConfigs:
    """Settings of every method; each method reads the model and its own."""

    model: ModelConfig = field(default_factory=ModelConfig)
    chains: ChainConfig = field(default_factory=ChainConfig)
    valuewalk: ValueWalkConfig = field(default_factory=ValueWalkConfig)
    nuts: NUTSConfig = field(default_factory=NUTSConfig)
    dhmc: DHMCConfig = field(default_factory=DHMCConfig)
    policywalk: PolicyWalkConfig = field(default_factory=PolicyWalkConfig)
    avril: AvrilConfig = field(default_factory=AvrilConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)



class Method(NamedTuple):
    """One tabular method.

    Attributes
    ----------
    sample : ``(mdp, demos, configs, log_prior, checkpoint_path) -> InferenceData``.
    help : one line for ``--help``.
    needs_transitions : whether it reads transition probabilities (the baselines: then no
        bayesian dynamics, and with empirical ones it runs on the estimated MDP) and takes
        state and state-action rewards only.
    run_line : ``(posterior attrs, sample_stats) -> str``, the method's figures on the line
        ``valuewalk sample`` prints after the run (None: none).
    """

    sample: Callable
    help: str
    needs_transitions: bool = True
    run_line: Callable[[dict, object], str] | None = None


def _valuewalk(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
    return sample_posterior(mdp, demos, c.model, c.valuewalk, c.chains, c.nuts, log_prior,
                            checkpoint_path, c.dynamics)


def _valuewalk_dhmc(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
    if c.dynamics.transitions == "bayesian":
        raise InputError("valuewalk-dhmc samples known or empirical dynamics; bayesian "
                         "dynamics are sampled by valuewalk", field="transitions")
    return sample_posterior(mdp, demos, c.model, dhmc_target(c.valuewalk), c.chains, c.dhmc,
                            log_prior, checkpoint_path, c.dynamics)


def dhmc_target(valuewalk: ValueWalkConfig) -> ValueWalkConfig:
    """The target settings discontinuous HMC runs on: its moves read the exact value alone, so
    ``auto`` correction and surrogate become ``trajectory`` and ``none`` (no guide to
    compute, no refraction tables); settings given explicitly are kept."""
    if valuewalk.correction == "auto" and not valuewalk.has_guide_options:
        return dataclasses.replace(valuewalk, correction="trajectory", surrogate="none")
    return valuewalk


def _policywalk(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
    return sample_policywalk(mdp, demos, c.model, c.policywalk, c.chains, log_prior,
                             checkpoint_path)


def _policywalk_hmc(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
    return sample_policywalk_hmc(mdp, demos, c.model, c.chains, c.nuts, log_prior,
                                 checkpoint_path)


def _elliptical_slice(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
    if log_prior is not None:
        raise InputError("elliptical slice sampling takes the configured normal prior, not a "
                         "custom log prior")
    return sample_elliptical_slice(mdp, demos, c.model, c.chains,
                                   checkpoint_path=checkpoint_path)


def _avril_fn(model_based: bool):
    def avril(mdp, demos, c: MethodConfigs, log_prior, checkpoint_path):
        del checkpoint_path  # a fit of seconds: nothing to resume
        if log_prior is not None:
            raise InputError("AVRIL's KL is closed form for the normal and laplace priors only")
        return sample_avril(mdp, demos, c.model,
                            dataclasses.replace(c.avril, model_based=model_based), c.chains)

    return avril


def _nuts_line(attrs, stats) -> str:
    line = (f"leapfrog steps per draw {float(stats['n_steps'].mean()):.1f}; "
            f"step size {float(stats['step_size'].mean()):.3g}; "
            f"divergences {int(stats['diverging'].sum())}")
    if attrs.get("correction_used") == "refraction":
        line += f"; log determinant {attrs['determinant_used']}, its jumps crossed by refraction"
    elif attrs.get("surrogate_used", "none") != "none":
        line += (f"; log determinant {attrs['determinant_used']}, guide surrogate "
                 f"{attrs['surrogate_used']}")
    if "whitening_used" in attrs:
        line += f"; whitening {attrs['whitening_used']}"
    return line


def _dhmc_line(attrs, stats) -> str:
    return (f"integration steps per draw {float(stats['n_steps'].mean()):.1f} "
            f"({float(stats['density_evaluations'].mean()):,.0f} density evaluations); "
            f"step size {float(stats['step_size'].mean()):.3g}; coordinate moves taken "
            f"{float(stats['coordinate_acceptance'].mean()):.2f}; whitening "
            f"{attrs.get('whitening_used', '?')}")


def _policywalk_line(attrs, stats) -> str:
    return f"acceptance rate {float(stats['acceptance_rate'].mean()):.3f}"


def _elliptical_line(attrs, stats) -> str:
    return f"likelihood evaluations per draw {float(stats['evaluations'].mean()):.1f}"


def _fit_line(attrs, stats) -> str:
    return f"final loss {attrs.get('final_loss', float('nan')):.4g}"


METHODS = {
    "valuewalk": Method(_valuewalk, "NUTS in value space (default)", needs_transitions=False,
                        run_line=_nuts_line),
    "valuewalk-dhmc": Method(_valuewalk_dhmc, "discontinuous HMC in value space: the exact "
                             "target by coordinate-wise moves across its jumps",
                             needs_transitions=False, run_line=_dhmc_line),
    "policywalk": Method(_policywalk, "Metropolis on a reward grid, re-solving the MDP",
                         run_line=_policywalk_line),
    "policywalk-hmc": Method(_policywalk_hmc, "NUTS in reward space, re-solving the MDP",
                             run_line=_nuts_line),
    "elliptical-slice": Method(_elliptical_slice, "elliptical slice sampling in reward space "
                               "(exact; measured not to converge at 144 states)",
                               run_line=_elliptical_line),
    "avril": Method(_avril_fn(False), "variational: draws from the fitted Gaussian",
                    run_line=_fit_line),
    "mb-avril": Method(_avril_fn(True), "model-based AVRIL, variational", run_line=_fit_line),
}

def choose_method(mdp, configs: MethodConfigs | None = None) -> tuple[str, str]:
    """``(method, reason)``: the exact sampler that ``--method auto`` takes for ``mdp``.

    ``valuewalk`` wherever its exact target costs a dense or banded log determinant a step
    (up to ``DENSE_DETERMINANT_MAX_STATES`` states, or a union pattern whose band is narrow,
    as on gridworlds), and wherever an option only ValueWalk has is set (a soft policy, no
    Jacobian, unknown dynamics, state-action-state rewards: then the configs ask for
    ValueWalk, approximate or not, and get it). ``policywalk-hmc`` otherwise: there
    ValueWalk's exact target needs a sparse LU of ``I - gamma P_pi`` at every leapfrog point
    (its cost at 10,000 random states: ``benchmarks/RESULTS.md``, section "scaling"), where
    PolicyWalk-HMC needs a policy iteration on successor lists a gradient. Never an
    approximate variant that was not asked for. Above ``EXACT_CONVERGED_MAX_STATES`` states
    the reason also says that no exact sampler has converged at that size in the benchmarks
    (one line, which ``valuewalk sample`` prints before sampling).
    """
    c = configs or MethodConfigs()
    if not c.valuewalk.is_exact:
        return "valuewalk", "the ValueWalk options ask for its approximate variant"
    method, reason = _exact_method(mdp, c)
    if mdp.num_states > EXACT_CONVERGED_MAX_STATES:
        reason += (f"; no exact sampler has converged above {EXACT_CONVERGED_MAX_STATES} "
                   "states in benchmarks/RESULTS.md (\"scaling\"): expect NOT CONVERGED, or "
                   "take the paper's variant, --policy soft --no-jacobian (converged at "
                   "10,000)")
    return method, reason


def _exact_method(mdp, c: MethodConfigs) -> tuple[str, str]:
    """:func:`choose_method` for an exact configuration, before its size note."""
    if not c.dynamics.is_known or c.model.reward_type == "state-action-state":
        return "valuewalk", ("unknown dynamics" if not c.dynamics.is_known
                             else "state-action-state rewards") + " are ValueWalk's alone"
    indices, probabilities = mdp.successors
    determinant, layout = c.valuewalk.determinant_layout(indices, probabilities > 0)
    if determinant == "banded":
        return "valuewalk", (f"exact target, {mdp.num_states} states with a banded log "
                             f"determinant (blocks of {layout.block_size})")
    if determinant == "dense":  # auto takes it up to DENSE_DETERMINANT_MAX_STATES states
        return "valuewalk", f"exact target, {mdp.num_states} states (dense log determinant)"
    if c.valuewalk.determinant != "auto":
        return "valuewalk", f"exact target with --determinant {c.valuewalk.determinant}"
    return "policywalk-hmc", (f"{mdp.num_states} states without a narrow band: ValueWalk's "
                              "exact target would need a sparse LU a leapfrog step")


def run_method(method: str, mdp, demos, configs: MethodConfigs | None = None, log_prior=None,
               checkpoint_path: str | os.PathLike | None = None):
    """Posterior draws of ``method`` as an InferenceData (see :mod:`valuewalk.tabular.results`).

    ``auto`` runs :func:`choose_method`'s choice, says it in an INFO record of the
    ``valuewalk`` logger before sampling (``logging.basicConfig(level=logging.INFO)`` shows it)
    and records it in ``posterior.attrs["method_choice"]`` (``attrs["method"]`` is the method
    that ran). ``posterior.attrs["rationality"]`` is the alpha the model assumed."""
    if method == AUTO:
        chosen, reason = choose_method(mdp, configs)
        LOGGER.info("method auto: %s (%s)", chosen, reason)
        posterior = run_method(chosen, mdp, demos, configs, log_prior, checkpoint_path)
        posterior.posterior.attrs["method_choice"] = f"auto: {chosen} ({reason})"
        return posterior
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of "
                         f"{', '.join([AUTO, *METHODS])}")
    c = configs or MethodConfigs()
    entry = METHODS[method]
    if entry.needs_transitions:
        if c.model.reward_type == "state-action-state":
            raise InputError(f"{method} supports state and state-action rewards; "
                             "state-action-state rewards are sampled by valuewalk")
        if c.dynamics.transitions == "bayesian":
            raise InputError(f"{method} needs transition probabilities: use transitions "
                             "known or empirical (bayesian dynamics are sampled by valuewalk)",
                             field="transitions")
        mdp, _ = model_for(mdp, demos, c.dynamics)  # empirical: the estimated MDP
    posterior = entry.sample(mdp, demos, c, log_prior, checkpoint_path)
    posterior.posterior.attrs["rationality"] = float(c.model.rationality)
    return posterior


def sample_to_file(method: str, mdp, demos, out_path: str | os.PathLike,
                   configs: MethodConfigs | None = None, log_prior=None,
                   checkpoint_path: str | os.PathLike | None = None):
    """Run ``method`` and write its posterior to ``out_path`` (ArviZ netCDF).

    While it runs, ``OUT.lock`` keeps a second run off the same file and ``OUT.ckpt.npz``
    (or ``checkpoint_path``) holds a checkpoint: after an interruption the same call resumes
    from it, and it is removed once the posterior is written.
    """
    from valuewalk.core.checkpoints import held_lock
    from valuewalk.core.results import save_posterior

    checkpoint = checkpoint_path or f"{out_path}.ckpt.npz"
    with held_lock(out_path):
        posterior = run_method(method, mdp, demos, configs, log_prior, checkpoint)
        save_posterior(out_path, posterior)
        with contextlib.suppress(FileNotFoundError):
            os.remove(checkpoint)
    return posterior
