"""Where to ask the expert next: rank a gridworld's states by the expected information an
expert's answer there carries about the reward (Reward-EIG), and compare with the baselines.

``vw.tabular.active.rank`` is what ``valuewalk query`` calls.
"""

from _size import pick

import valuewalk as vw

vw.enable_x64()

mdp, true_reward = vw.tabular.gridworld(3)
demos = vw.tabular.boltzmann_demonstrations(mdp, true_reward, num_pairs=20, rationality=1.0)
configs = vw.tabular.MethodConfigs(
    model=vw.tabular.ModelConfig(rationality=1.0),
    chains=vw.ChainConfig(num_chains=2, num_warmup=pick(1000, 100), num_samples=pick(1000, 100),
                          progress=False))
posterior = vw.tabular.sample(mdp, demos, configs)
print(f"demonstrated states: {sorted(set(demos.states.tolist()))}")
for acquisition in ("reward-eig", "optimal-action-eig", "action-entropy", "reward-variance"):
    table = vw.tabular.active.rank(mdp, posterior, acquisition)
    best = ", ".join(f"{row.state} ({row.value:.3f} +- {row.error:.3f})"
                     for row in table.head(3).itertuples())
    print(f"{acquisition:>19}: best queries {best}")
