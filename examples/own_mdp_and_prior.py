"""Your own MDP and your own reward prior.

A five-state corridor: action 0 steps left, action 1 steps right (each succeeds with
probability 0.9, else the agent stays), and the right end is terminal. The expert walks right.
We bring a Laplace prior of our own, written as a JAX function of the reward, and sample the
exact reward posterior.
"""

import jax.numpy as jnp
import numpy as np
from _size import pick

import valuewalk as vw

vw.enable_x64()  # valuewalk samples in float64

num_states, num_actions = 5, 2
transitions = np.zeros((num_states, num_actions, num_states))
for state in range(num_states):
    left, right = max(state - 1, 0), min(state + 1, num_states - 1)
    transitions[state, 0, left] += 0.9
    transitions[state, 1, right] += 0.9
    transitions[state, :, state] += 0.1
terminal = np.zeros(num_states, dtype=bool)
terminal[-1] = True
mdp = vw.tabular.TabularMDP(transitions, discount=0.9, terminal=terminal)

# 40 demonstrated pairs: mostly "right", sometimes "left" (a Boltzmann expert)
rng = np.random.default_rng(0)
states = rng.integers(0, num_states - 1, size=40)
actions = (rng.uniform(size=40) < 0.85).astype(int)
demos = vw.tabular.Demonstrations(states, actions)


def laplace_prior(reward):
    """log p(R): independent Laplace(0, 2) on every state's reward."""
    return -jnp.sum(jnp.abs(reward)) / 2.0


configs = vw.tabular.MethodConfigs(
    model=vw.tabular.ModelConfig(rationality=2.0),
    chains=vw.ChainConfig(num_chains=4, num_warmup=pick(1000, 100),
                          num_samples=pick(1000, 100), progress=False))
posterior = vw.tabular.sample(mdp, demos, configs, log_prior=laplace_prior)

diagnosis = vw.diagnose(posterior)
print(diagnosis.summary)
print(f"max R-hat {diagnosis.max_rhat:.3f}, min ESS {diagnosis.min_ess:.0f}, "
      f"converged: {diagnosis.converged}")
for note in diagnosis.warnings:
    print("warning:", note)
