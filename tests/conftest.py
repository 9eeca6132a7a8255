"""Shared fixtures: the contract schemas and the paper scenario."""

import json
import signal
from pathlib import Path

import jsonschema
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "testbed" / "schemas"  # the project's own copies of the format schemas


@pytest.fixture(scope="session")
def plan_validator():
    """A validator for wetbed.plan/1, from the project's copy of its schema."""
    schema = json.loads((SCHEMAS / "wetbed.plan.json").read_text())
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="session")
def paper20():
    """The paper scenario, loaded from scenarios/paper20.toml."""
    from testbed.config.scenario import load

    return load(ROOT / "scenarios" / "paper20.toml")


@pytest.fixture(scope="session")
def report_validator():
    """A validator for wetbed.report/1, from the project's copy of its schema."""
    schema = json.loads((SCHEMAS / "wetbed.report.json").read_text())
    return jsonschema.Draft202012Validator(schema)


def default_sigint() -> None:
    """Give a child Ctrl-C's default action: a shell starts background jobs with SIGINT ignored,
    which every child inherits (a test suite run with `&` would otherwise never see Ctrl-C)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
