"""Global planning for robotic wireless energy transfer: pure computation, no I/O.

A scheme plug-in is a function `(problem: planner.Problem, *, seed: int) -> planner.Plan`;
`planner.plan_scheme(name, problem, seed=...)` runs any scheme, built-in or plug-in, by name.
"""

from planner.errors import BadInputError, FaultError, WetbedError
from planner.plan import Plan, make_plan
from planner.plugins import PluginError
from planner.problem import Problem, SearchBudget
from planner.schemes import SCHEMES, list_schemes, plan_scheme, resolve_scheme

__all__ = ["SCHEMES", "BadInputError", "FaultError", "Plan", "PluginError", "Problem", "SearchBudget",
           "WetbedError", "list_schemes", "make_plan", "plan_scheme", "resolve_scheme"]
