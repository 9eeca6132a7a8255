"""`python -m testbed`: the same command line as `wetbed`."""

from testbed.cli import main

raise SystemExit(main())
