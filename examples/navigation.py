"""Safe navigation with continuous (Box) actions: the expert detours around a hazard the
demonstrations never enter; the posterior is unsure there, and a risk-averse apprentice keeps
away from it.

``vw.experiments.run_navigation`` is what ``valuewalk navigation`` calls. It writes
``report.json`` (returns, hazard rates, convergence) and ``navigation.png`` into ``out_dir``.
"""

import json
import tempfile

from _size import pick

import valuewalk as vw

vw.enable_x64()

out = tempfile.mkdtemp(prefix="valuewalk-navigation-")
config = vw.experiments.NavigationConfig(
    out_dir=out, trajectories=pick(5, 2), episodes=pick(100, 3),
    normaliser_size=pick(256, 32), value_size=pick(64, 16), grid_spacing=pick(0.5, 2.0),
    sampler_settings=vw.NUTSConfig(max_tree_depth=pick(10, 4)),
    chains=vw.ChainConfig(num_chains=pick(4, 2), num_warmup=pick(300, 10),
                          num_samples=pick(300, 10), target_ess=pick(400.0, None),
                          max_minutes=pick(30.0, 0.5), progress=False),
    progress=False)
report = vw.experiments.run_navigation(config)
print(json.dumps({key: report[key] for key in ("converged", "max_rhat_reward",
                                               "min_ess_reward")}, indent=2))
print(f"wrote {out}/report.json and {out}/navigation.png")
