"""Unknown dynamics: only the demonstrations' (state, action, next state) triples.

The 3 x 3 gridworld's transition probabilities are hidden from the sampler; it sees the MDP's
sizes, discount and terminal states (an :class:`MDPStructure`), and the demonstrations with
their next states. ``empirical`` plans in the estimated transitions; ``bayesian`` samples the
transitions jointly with the values (a Dirichlet prior on each row).
"""

from _size import pick

import valuewalk as vw

vw.enable_x64()

mdp, true_reward = vw.tabular.gridworld(3)
demos = vw.tabular.boltzmann_demonstrations(mdp, true_reward, num_pairs=pick(200, 60),
                                            rationality=1.0)  # records next states
structure = vw.tabular.MDPStructure(mdp.num_states, mdp.num_actions, mdp.discount,
                                    mdp.terminal)
chains = vw.ChainConfig(num_chains=2, num_warmup=pick(1000, 100), num_samples=pick(1000, 100),
                        progress=False)

for transitions in ("empirical", "bayesian"):
    configs = vw.tabular.MethodConfigs(
        model=vw.tabular.ModelConfig(rationality=1.0), chains=chains,
        dynamics=vw.tabular.DynamicsConfig(transitions=transitions))
    posterior = vw.tabular.sample(structure, demos, configs, method="valuewalk")
    mean = posterior.draws("reward").mean(axis=(0, 1))
    diagnosis = vw.diagnose(posterior)
    print(f"{transitions:9s} posterior mean reward: {mean.round(2)}  "
          f"(max R-hat {diagnosis.max_rhat:.3f}, min ESS {diagnosis.min_ess:.0f})")
print(f"true reward:               {true_reward.round(2)}")
