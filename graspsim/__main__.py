"""`python -m graspsim`: the `graspsim` command, for an environment whose scripts folder is not on PATH."""

from graspsim.cli import main

raise SystemExit(main())
