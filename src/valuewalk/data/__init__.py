"""Demonstrations, both kinds, and their files: the one data layer.

- :mod:`valuewalk.data.demonstrations`: tabular (state, action[, next state]) pairs,
  :class:`Demonstrations`, and their ``.npz`` files;
- :mod:`valuewalk.data.transitions`: continuous-state transitions, :class:`Transitions`, their
  ``.npz`` files and the paper's held-out splits;
- :mod:`valuewalk.data.minari`: :class:`Transitions` as Minari datasets.

The layer sits on :mod:`valuewalk.core` (its npz helpers, :mod:`valuewalk.core.npz`) and below
``tabular`` and ``continuous``: it knows no MDP and no environment (a tabular MDP's own file is
the model's, :mod:`valuewalk.tabular.mdp.io`). Names load on first use.
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

# public name -> module that defines it
_API = {
    "Demonstrations": "valuewalk.data.demonstrations",
    "load_demonstrations": "valuewalk.data.demonstrations",
    "save_demonstrations": "valuewalk.data.demonstrations",
    "Transitions": "valuewalk.data.transitions",
    "load_transitions": "valuewalk.data.transitions",
    "save_transitions": "valuewalk.data.transitions",
    "paper_splits": "valuewalk.data.transitions",
    "training_and_test": "valuewalk.data.transitions",
    "NUM_TEST_TRAJECTORIES": "valuewalk.data.transitions",
    "read_minari": "valuewalk.data.minari",
    "write_minari": "valuewalk.data.minari",
}

__all__ = list(_API)

__getattr__, __dir__ = lazy_names(__name__, _API, __all__)
