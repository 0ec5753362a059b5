import sys

from valuewalk.cli import main

sys.exit(main())
