"""Comparing models with ArviZ: which expert rationality alpha do the demonstrations support?

Every posterior file holds ``observed_data`` (the demonstrations) and ``log_likelihood`` (each
pair's log-likelihood at each draw), so ``az.loo`` and ``az.compare`` work on them as on any
ArviZ model. The demonstrations come from an expert with alpha = 1.
"""

import arviz as az
from _size import pick

import valuewalk as vw

vw.enable_x64()

mdp, true_reward = vw.tabular.gridworld(3)
demos = vw.tabular.boltzmann_demonstrations(mdp, true_reward, num_pairs=60, rationality=1.0,
                                            seed=3)
chains = vw.ChainConfig(num_chains=2, num_warmup=pick(1000, 150), num_samples=pick(1000, 100),
                        progress=False)
posteriors = {
    f"alpha={alpha}": vw.tabular.sample(mdp, demos, vw.tabular.MethodConfigs(
        model=vw.tabular.ModelConfig(rationality=alpha), chains=chains)).inference_data
    for alpha in pick((0.05, 1.0, 5.0), (0.05, 1.0))
}
table = az.compare(posteriors)
print(table[["rank", "elpd_loo", "p_loo", "elpd_diff", "dse", "weight"]].round(2))
