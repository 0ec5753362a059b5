"""Acting on a tabular posterior: where to ask the expert next (:mod:`.active`) and the
risk-aware BROIL apprentice (:mod:`.robust`)."""
