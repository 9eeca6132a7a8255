"""wetbed's one exception family: the command line maps each class to its exit status."""

from __future__ import annotations


class WetbedError(Exception):
    """Anything wetbed reports as an expected failure (never a bug); exit status `exit_code`."""

    exit_code = 1


class BadInputError(WetbedError, ValueError):
    """The user's input is wrong: a scenario, plan, log, flag or plug-in. Nothing was started."""

    exit_code = 2


class FaultError(WetbedError, RuntimeError):
    """Something failed while running: a round's fault, a process that did not come up."""

    exit_code = 1
