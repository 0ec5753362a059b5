"""How big the examples run: full size by default; ``VALUEWALK_EXAMPLES_SMALL=1`` (what the
test suite sets) shrinks every budget so that each example finishes in well under a minute."""

import os

SMALL = os.environ.get("VALUEWALK_EXAMPLES_SMALL") == "1"


def pick(full, small):
    """``full`` normally, ``small`` under ``VALUEWALK_EXAMPLES_SMALL=1``."""
    return small if SMALL else full
