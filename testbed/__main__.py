"""`python -m testbed`: the same command line as `wetbed`."""

from testbed.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
