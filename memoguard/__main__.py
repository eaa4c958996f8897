"""`python -m memoguard`: the command line (the one module of the core that reaches up to viz)."""

from memoguard.viz.cli import main

raise SystemExit(main())
