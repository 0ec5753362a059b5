"""The presets: each environment's default Q-model and the budgets of ``control run``."""

import numpy as np
import pytest

from valuewalk.continuous.presets import PRESETS, preset_chains, preset_for
from valuewalk.continuous.q_models import Q_MODELS
from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions


def test_the_default_q_model_is_the_presets_and_linear():
    """The model table's choice (RESULTS.md, "continuous models"): last-layer on CartPole and
    Acrobot, features on LunarLander and on environments without a preset with Discrete
    actions, last-layer on those with Box actions ("pendulum diagnosis")."""
    chosen = {env_id: preset.model.q_model for env_id, preset in PRESETS.items()}
    assert chosen == {"CartPole-v1": "last-layer", "Acrobot-v1": "last-layer",
                      "LunarLander-v3": "features"}
    assert set(chosen.values()) <= set(Q_MODELS)
    # issue 54's diagnosis: the features' weight prior sd 3 on LunarLander, where the default
    # still trails the network (control run prints the preset's shortfall); 1 elsewhere
    assert {env_id: preset.model.weight_prior_std for env_id, preset in PRESETS.items()} == {
        "CartPole-v1": 1.0, "Acrobot-v1": 1.0, "LunarLander-v3": 3.0}
    assert [env_id for env_id, preset in PRESETS.items() if preset.shortfall] == [
        "LunarLander-v3"]
    observations = np.random.default_rng(0).normal(size=(6, 3))
    data = Transitions(observations=observations, actions=np.zeros(6, dtype=int),
                       next_observations=observations + 0.1, terminated=np.zeros(6, bool),
                       truncated=np.zeros(6, bool), episode=np.zeros(6, dtype=int),
                       returns=np.zeros(1))
    other = preset_for("MountainCar-v0", data)
    assert other.model.q_model == "features"
    assert other.model.lengthscale == pytest.approx(0.1 * np.sqrt(3))
    # Box actions without a preset: last-layer (the Pendulum and navigation measurements)
    box = Transitions(observations=observations, actions=np.zeros((6, 1)),
                      next_observations=observations + 0.1, terminated=np.zeros(6, bool),
                      truncated=np.zeros(6, bool), episode=np.zeros(6, dtype=int),
                      returns=np.zeros(1))
    assert preset_for("Pendulum-v1", box).model.q_model == "last-layer"
    assert "last-layer for Box actions" in preset_for("Pendulum-v1", box).source
    # the measured shortfall against the (unconverged) network, which control run prints
    assert "trails the paper's network" in preset_for("Pendulum-v1", box).shortfall
    assert preset_for("MountainCar-v0", data).shortfall == ""


def test_budgets():
    converge = preset_chains("Acrobot-v1", budget="converge")
    assert (converge.num_warmup, converge.num_samples) == (300, 200)
    assert (converge.max_rhat, converge.target_ess) == (1.01, 400.0)
    paper = preset_chains("LunarLander-v3", budget="paper")
    assert (paper.num_warmup, paper.num_samples) == (4000, 10000)
    with pytest.raises(InputError, match="budget must be one of"):
        preset_chains("Acrobot-v1", budget="forever")
