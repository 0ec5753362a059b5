import sys

from valuewalk.cli import run

sys.exit(run())
