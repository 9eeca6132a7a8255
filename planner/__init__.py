"""Global planning for robotic wireless energy transfer: pure computation, no I/O.

A scheme plug-in is a function `(problem: planner.Problem, *, seed: int) -> planner.Plan`;
`planner.plan_scheme(name, problem, seed=...)` runs any scheme, built-in or plug-in, by name.
The names below are imported when first used, so that `import planner.errors` (which every
process of a round does) costs nothing more.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planner.errors import BadInputError, FaultError, WetbedError
    from planner.plan import Plan, make_plan
    from planner.plugins import PluginError
    from planner.problem import Problem, SearchBudget
    from planner.schemes import SCHEMES, list_schemes, plan_scheme, resolve_scheme

_WHERE = {
    "BadInputError": "errors", "FaultError": "errors", "WetbedError": "errors",
    "Plan": "plan", "make_plan": "plan", "PluginError": "plugins",
    "Problem": "problem", "SearchBudget": "problem",
    "SCHEMES": "schemes", "list_schemes": "schemes", "plan_scheme": "schemes", "resolve_scheme": "schemes",
}
__all__ = ["SCHEMES", "BadInputError", "FaultError", "Plan", "PluginError", "Problem", "SearchBudget",
           "WetbedError", "list_schemes", "make_plan", "plan_scheme", "resolve_scheme"]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    return getattr(import_module(f"planner.{_WHERE[name]}"), name)
