"""The reward posterior beyond the evaluation points: a (warped) GP fitted to the reward draws.

ValueWalk's draws give the reward only at the evaluation points ``x_m = state ⊕ action``
(one-hot for Discrete actions). :func:`fit_reward_gp` fits a Gaussian process to those draws
and :meth:`RewardGP.predict_reward` predicts the reward posterior at new states and actions:

1. **Warp** (optional). Where the draws at a point are far from Gaussian (skewed by the hard
   max in the Bellman equation, or heavy-tailed), a Gaussian process on the raw values
   misstates the tails. The draws are standardised by their pooled mean and sd and passed
   through one monotone Yeo-Johnson map ``z = g_lambda(r)``; ``lambda`` maximises the summed
   Gaussian log-likelihood of every point's draws after the map (with the map's Jacobian).
   ``warp="auto"`` warps when the median |skewness| of the points' draws exceeds 0.5.
2. **GP** on ``z``: zero mean, RBF kernel with a nugget, ``k(x, x') = v exp(-|x - x'|^2 /
   (2 l^2)) + n [x = x']``. ``l`` and the share of ``n`` are chosen by the marginal likelihood of
   the draws (each draw a realisation of the field) over a grid around the model's own
   length-scale; ``v + n`` is the pooled variance of ``z``.
3. **Prediction**: for every draw ``d``, the GP's conditional at the new inputs given that
   draw's values at the points, ``N(m + k_x K^-1 (z_d - m), k_xx - k_x K^-1 k_x^T)``, one
   sample each, mapped back by ``g^-1``. The predictive is the mixture over draws, so the
   spread of the reward posterior at the points carries over, and far from every point the
   prediction falls back to the prior: mean ``m``, the prior mean, and the prior's spread.
   ``m`` is 0 (the draws' pooled mean) unless a ``far_reward`` is given: the ``pessimistic``
   rule (:func:`pessimistic_far_reward`) puts it below every demonstrated reward, so that
   the draws away from the demonstrations hold losses (the navigation task's default, issue
   58: with the pooled mean the draws there held none, and no risk measure could price the
   hazard the expert avoids).

Calibration (:func:`held_out_calibration`): refit without a random fifth of the points and
count how often those points' own posterior draws fall inside the predicted central 50% and
90% intervals.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import stats
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from valuewalk.core.errors import InputError

__all__ = [
    "WARPS", "SKEW_THRESHOLD", "LENGTHSCALE_FACTORS", "NUGGET_SHARES", "LAMBDAS", "MAX_POINTS",
    "Warp", "fit_warp", "RewardPrediction", "QUANTILES", "RewardGP", "fit_reward_gp",
    "held_out_calibration", "StoredRewards", "stored_rewards", "reward_gp_from_posterior",
    "FAR_PRIORS", "FAR_MARGIN", "pessimistic_far_reward", "far_reward_of",
]

WARPS = ("auto", "yeo-johnson", "none")
SKEW_THRESHOLD = 0.5
LENGTHSCALE_FACTORS = (0.5, 0.71, 1.0, 1.41, 2.0)
NUGGET_SHARES = (0.01, 0.03, 0.1, 0.3)
LAMBDAS = np.linspace(-1.0, 3.0, 41)
MAX_POINTS = 1500


def _rbf(first: np.ndarray, second: np.ndarray, lengthscale: float) -> np.ndarray:
    squared = (np.sum(first**2, 1)[:, None] + np.sum(second**2, 1)[None, :]
               - 2.0 * first @ second.T)
    return np.exp(-np.maximum(squared, 0.0) / (2.0 * lengthscale**2))


def _yeo_johnson(values: np.ndarray, lam: float) -> np.ndarray:
    return stats.yeojohnson(values.ravel(), lmbda=lam).reshape(values.shape)


def _yeo_johnson_inverse(z: np.ndarray, lam: float) -> np.ndarray:
    out = np.empty_like(z)
    positive = z >= 0
    if abs(lam) > 1e-12:
        out[positive] = np.power(np.maximum(z[positive] * lam + 1, 1e-300), 1 / lam) - 1
    else:
        out[positive] = np.expm1(z[positive])
    if abs(lam - 2) > 1e-12:
        out[~positive] = 1 - np.power(np.maximum(1 - (2 - lam) * z[~positive], 1e-300),
                                      1 / (2 - lam))
    else:
        out[~positive] = -np.expm1(-z[~positive])
    return out


def _yeo_johnson_log_jacobian(values: np.ndarray, lam: float) -> float:
    return float(np.sum((lam - 1) * np.sign(values) * np.log1p(np.abs(values))))


class Warp(NamedTuple):
    """``z = yeo_johnson((r - shift) / scale; lam)``; ``lam`` None: no warp (``z`` standardised
    only)."""

    shift: float
    scale: float
    lam: float | None

    def forward(self, rewards: np.ndarray) -> np.ndarray:
        standard = (rewards - self.shift) / self.scale
        return standard if self.lam is None else _yeo_johnson(standard, self.lam)

    def inverse(self, z: np.ndarray) -> np.ndarray:
        standard = z if self.lam is None else _yeo_johnson_inverse(z, self.lam)
        return self.shift + self.scale * standard


def fit_warp(draws: np.ndarray, warp: str = "auto") -> Warp:
    """The warp of the module docstring for ``draws [D, M]``."""
    if warp not in WARPS:
        raise InputError(f"warp must be one of {', '.join(WARPS)}, got {warp!r}")
    shift, scale = float(draws.mean()), float(draws.std()) or 1.0
    if warp == "none":
        return Warp(shift, scale, None)
    standard = (draws - shift) / scale
    if warp == "auto":
        skewness = np.abs(stats.skew(standard, axis=0))
        if not np.median(skewness) > SKEW_THRESHOLD:
            return Warp(shift, scale, None)

    def score(lam):
        z = _yeo_johnson(standard, lam)
        variance = np.maximum(z.var(axis=0), 1e-300)
        return -0.5 * draws.shape[0] * np.sum(np.log(variance)) + _yeo_johnson_log_jacobian(
            standard, lam)

    return Warp(shift, scale, float(LAMBDAS[int(np.argmax([score(lam) for lam in LAMBDAS]))]))


class RewardPrediction(NamedTuple):
    """The predicted reward posterior at ``B`` inputs: ``draws [D, B]`` (one per posterior
    draw), the predictive ``mean`` and ``sd`` (in closed form without a warp, from the draws
    with one) and ``quantiles [5, B]`` of the draws at :data:`QUANTILES`."""

    draws: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    quantiles: np.ndarray


QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass(frozen=True)
class RewardGP:
    """A GP fitted to reward draws; see the module docstring. Build with :func:`fit_reward_gp`.

    Attributes
    ----------
    points : ``[M, p]`` evaluation inputs (raw state ⊕ action encoding).
    weights : ``[M, D]`` ``K^-1 z_d`` for every draw.
    lengthscale, signal_variance, nugget : the fitted kernel (in warped units).
    warp : the marginal map.
    num_actions : Discrete actions (one-hot encoded), or None for Box actions.
    far_mean : the GP's prior mean (in warped units), which the prediction reverts to away
        from the points: 0 (the draws' pooled mean) unless :func:`fit_reward_gp` was given a
        ``far_reward``.
    """

    points: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    factor: tuple = field(repr=False)
    lengthscale: float
    signal_variance: float
    nugget: float
    warp: Warp
    num_actions: int | None
    far_mean: float = 0.0

    def inputs(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``[B, p]``: ``states [B, d]`` ⊕ ``actions`` (``[B]`` integers, one-hot encoded, or
        ``[B, k]`` for Box actions), validated."""
        states, actions = np.asarray(states), np.asarray(actions)
        if states.ndim != 2 or not np.issubdtype(states.dtype, np.number):
            raise InputError(f"states must be a [B, d] array of numbers, got shape "
                             f"{states.shape} and dtype {states.dtype}")
        count = states.shape[0]
        if self.num_actions is not None:
            if (actions.shape != (count,) or not np.issubdtype(actions.dtype, np.number)
                    or not np.all(np.isfinite(actions)) or np.any(actions != np.round(actions))
                    or np.any(actions < 0) or np.any(actions >= self.num_actions)):
                raise InputError(f"actions must be {count} integers in [0, {self.num_actions})")
            encoded = np.eye(self.num_actions)[actions.astype(int)]
        else:
            if (actions.ndim != 2 or actions.shape[0] != count
                    or not np.issubdtype(actions.dtype, np.number)):
                raise InputError(f"actions must be a [{count}, k] array of numbers, got shape "
                                 f"{actions.shape}")
            encoded = actions.astype(np.float64)
        inputs = np.concatenate([states.astype(np.float64), encoded], axis=1)
        if inputs.shape[1] != self.points.shape[1]:
            raise InputError(f"states and actions give {inputs.shape[1]} inputs per row; this "
                             f"posterior's evaluation points have {self.points.shape[1]}")
        if not np.all(np.isfinite(inputs)):
            raise InputError("states and actions must be finite (found NaN or inf)")
        return inputs

    def predict_reward(self, states: np.ndarray, actions: np.ndarray, seed: int = 0,
                       batch: int = 4096) -> RewardPrediction:
        """The reward posterior at ``states [B, d]`` with ``actions``; see the module
        docstring."""
        return self.predict_at_inputs(self.inputs(states, actions), seed, batch)

    def predict_at_inputs(self, inputs: np.ndarray, seed: int = 0,
                          batch: int = 4096) -> RewardPrediction:
        """As :meth:`predict_reward`, at encoded ``inputs [B, p]``."""
        rng = np.random.default_rng(seed)
        means, variances = [], []
        for start in range(0, len(inputs), batch):
            cross = self.signal_variance * _rbf(inputs[start:start + batch], self.points,
                                                self.lengthscale)  # [b, M]
            means.append(self.far_mean + cross @ self.weights)  # [b, D]
            solved = solve_triangular(self.factor[0], cross.T, lower=self.factor[1])
            variances.append(np.maximum(self.signal_variance + self.nugget
                                        - np.sum(solved**2, axis=0), 1e-12))
        mean, variance = np.concatenate(means).T, np.concatenate(variances)  # [D, B], [B]
        draws = self.warp.inverse(mean + np.sqrt(variance) * rng.standard_normal(mean.shape))
        if self.warp.lam is None:  # the mixture's moments in closed form, free of MC noise
            scale = self.warp.scale
            centre = self.warp.shift + scale * mean.mean(0)
            spread = scale * np.sqrt(mean.var(0) + variance)
        else:
            centre, spread = draws.mean(0), draws.std(0)
        return RewardPrediction(draws, centre, spread, np.quantile(draws, QUANTILES, axis=0))


def _factor(points, lengthscale, signal, nugget):
    covariance = signal * _rbf(points, points, lengthscale) + nugget * np.eye(len(points))
    return cho_factor(covariance, lower=True)


FAR_PRIORS = ("mean", "pessimistic")
FAR_MARGIN = 3.0


def pessimistic_far_reward(draws: np.ndarray, margin: float = FAR_MARGIN) -> float:
    """The reward assumed away from the evaluation points by the ``pessimistic`` rule: the
    lowest posterior-mean reward of any point, less ``margin`` times the draws' pooled sd
    (``draws [D, M]``). What it encodes: an expert's demonstrations avoid what they do not
    visit, so an unvisited state-action is taken to be worse than every demonstrated one; it
    is an assumption of the prior, not something the demonstrations show."""
    draws = np.asarray(draws, dtype=np.float64)
    if not (np.isfinite(margin) and margin >= 0):
        raise InputError(f"the far-reward margin must be non-negative, got {margin}",
                         field="far_margin")
    return float(draws.mean(axis=0).min() - margin * draws.std())


def far_reward_of(draws: np.ndarray, far_prior: str, margin: float = FAR_MARGIN
                  ) -> float | None:
    """``far_reward`` for :func:`fit_reward_gp` by the rule ``far_prior``: ``mean`` (None: the
    draws' pooled mean, as a zero-mean GP on the standardised draws) or ``pessimistic``
    (:func:`pessimistic_far_reward`)."""
    if far_prior not in FAR_PRIORS:
        raise InputError(f"far prior must be one of {', '.join(FAR_PRIORS)}, got "
                         f"{far_prior!r}", field="far_prior")
    return None if far_prior == "mean" else pessimistic_far_reward(draws, margin)


def fit_reward_gp(points: np.ndarray, draws: np.ndarray, lengthscale: float,
                  warp: str = "auto", num_actions: int | None = None,
                  max_points: int = MAX_POINTS, seed: int = 0,
                  far_reward: float | None = None) -> RewardGP:
    """Fit to ``draws [D, M]`` of the rewards at ``points [M, p]``.

    ``lengthscale`` is the centre of the search (the model's GP length-scale). Above
    ``max_points`` points a random subset of that size is used. ``far_reward`` (None: the
    draws' pooled mean) is the GP's prior mean, in reward units: the prediction reverts to it
    away from the points (the kernel is chosen as without it, on the draws about their pooled
    mean; the conditional is taken about ``far_reward``). :func:`pessimistic_far_reward` is
    a rule for it.
    """
    points = np.asarray(points, dtype=np.float64)
    draws = np.asarray(draws, dtype=np.float64)
    if draws.ndim != 2 or points.ndim != 2 or draws.shape[1] != points.shape[0]:
        raise InputError(f"reward draws [D, M] must match points [M, p], got {draws.shape} "
                         f"and {points.shape}")
    if draws.shape[0] < 2 or not np.all(np.isfinite(draws)):
        raise InputError("fitting the reward GP needs at least 2 finite draws")
    if len(points) > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(points), max_points, False))
        points, draws = points[keep], draws[:, keep]
    warp_map = fit_warp(draws, warp)
    z = warp_map.forward(draws)  # [D, M]
    if far_reward is None:
        far_mean = 0.0
    else:
        if not np.isfinite(far_reward):
            raise InputError(f"far_reward must be finite, got {far_reward}", field="far_reward")
        far_mean = float(warp_map.forward(np.array([[float(far_reward)]]))[0, 0])
    total = float(z.var()) or 1.0
    best = None
    for factor in LENGTHSCALE_FACTORS:
        for share in NUGGET_SHARES:
            candidate = lengthscale * factor
            signal, nugget = (1 - share) * total, share * total
            try:
                chol = _factor(points, candidate, signal, nugget)
            except np.linalg.LinAlgError:
                continue
            solved = cho_solve(chol, z.T)  # [M, D]
            log_det = 2 * np.sum(np.log(np.diag(chol[0])))
            score = -0.5 * np.sum(z.T * solved) - 0.5 * z.shape[0] * log_det
            if best is None or score > best[0]:
                best = (score, candidate, signal, nugget, chol, solved)
    _, fitted, signal, nugget, chol, solved = best
    if far_mean:
        solved = cho_solve(chol, z.T - far_mean)
    return RewardGP(points, solved, chol, float(fitted), float(signal), float(nugget), warp_map,
                    num_actions, far_mean)


def held_out_calibration(points: np.ndarray, draws: np.ndarray, lengthscale: float,
                         warp: str = "auto", held_out: float = 0.2, seed: int = 0,
                         far_reward: float | None = None) -> dict:
    """Coverage of the predicted central 50% and 90% intervals at held-out points.

    A random ``held_out`` share of the points is left out of the fit; at each, the interval
    comes from the predictive draws and the coverage counts that point's own posterior draws
    inside it. A calibrated fit covers about 0.5 and 0.9.
    """
    rng = np.random.default_rng(seed)
    size = points.shape[0]
    test = np.zeros(size, bool)
    test[rng.choice(size, max(1, int(round(held_out * size))), replace=False)] = True
    gp = fit_reward_gp(points[~test], draws[:, ~test], lengthscale, warp, seed=seed,
                       far_reward=far_reward)
    prediction = gp.predict_at_inputs(points[test], seed=seed).draws
    truth = draws[:, test]
    result = {"held_out_points": int(test.sum()), "warped": gp.warp.lam is not None,
              "lengthscale": gp.lengthscale}
    for level in (0.5, 0.9):
        low, high = np.quantile(prediction, [(1 - level) / 2, (1 + level) / 2], axis=0)
        result[f"coverage_{int(level * 100)}"] = float(np.mean((truth >= low) & (truth <= high)))
    return result


class StoredRewards(NamedTuple):
    """A posterior file's reward draws: ``points [M, p]``, ``draws [D, M]``, the model's GP
    ``lengthscale`` and ``num_actions`` (None for Box actions)."""

    points: np.ndarray
    draws: np.ndarray
    lengthscale: float
    num_actions: int | None


def stored_rewards(posterior, max_draws: int = 200) -> StoredRewards:
    """The reward draws of a continuous ValueWalk posterior (the
    :class:`~valuewalk.core.posterior.Posterior` of :func:`valuewalk.continuous.sample`, or
    its file's InferenceData) at its stored points, chains pooled and thinned evenly to
    ``max_draws``."""
    import json

    from valuewalk.core.posterior import inference_data_of

    posterior = inference_data_of(posterior)
    attrs = posterior.posterior.attrs
    if "constant_data" not in posterior.groups() or "reward_inputs" not in \
            posterior.constant_data or "action_space" not in attrs:
        raise InputError("this posterior has no reward inputs; it was not written by "
                         "continuous ValueWalk (or by a version before reward prediction)")
    points = np.asarray(posterior.constant_data["reward_inputs"].values)
    rewards = np.asarray(posterior.posterior["reward"].values)
    rewards = rewards.reshape(-1, rewards.shape[-1])
    rewards = rewards[np.linspace(0, len(rewards) - 1, min(max_draws, len(rewards))).astype(int)]
    lengthscale = json.loads(attrs["configuration"])["model"]["lengthscale"]
    return StoredRewards(points, rewards, float(lengthscale),
                         json.loads(attrs["action_space"]).get("discrete"))


def reward_gp_from_posterior(posterior, warp: str = "auto", max_draws: int = 200,
                             seed: int = 0, far_prior: str = "mean",
                             far_margin: float = FAR_MARGIN) -> RewardGP:
    """:func:`fit_reward_gp` on the stored reward draws of a posterior (see
    :func:`stored_rewards`), centred on the model's own length-scale, with the far reward of
    the rule ``far_prior`` (:func:`far_reward_of`)."""
    stored = stored_rewards(posterior, max_draws)
    return fit_reward_gp(stored.points, stored.draws, stored.lengthscale, warp,
                         stored.num_actions, seed=seed,
                         far_reward=far_reward_of(stored.draws, far_prior, far_margin))
