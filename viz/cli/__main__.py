"""`python -m memoguard.viz.cli`: the command line, as the `memoguard` console script runs it."""

import sys

from memoguard.viz.cli import main

sys.exit(main())
