"""The tabular methods, each a model and its sampler or fit: ValueWalk (:mod:`.valuewalk`, and
its joint posterior with Bayesian dynamics, :mod:`.bayesian_dynamics`), PolicyWalk and
PolicyWalk-HMC (reward space, re-solving the MDP), elliptical slice sampling and AVRIL. The
registry that runs them by name is :mod:`valuewalk.tabular.methods`."""
