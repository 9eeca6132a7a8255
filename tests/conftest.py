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


TIERS = ("unit", "process", "e2e")
# A test file's tier (pyproject.toml describes them), unless the file or the test says otherwise;
# a file not named here is `unit`, the tier `make test-fast` runs.
FILE_TIERS = {
    "test_bus.py": "process", "test_distributed.py": "process", "test_processes.py": "process",
    "test_regions.py": "process", "test_recorder.py": "process",
    "test_centralized.py": "e2e", "test_cli.py": "e2e", "test_compat.py": "e2e", "test_examples.py": "e2e",
    "test_hil_compare.py": "e2e", "test_replay.py": "e2e",
}


def pytest_collection_modifyitems(items):
    """Give every test exactly one tier."""
    for item in items:
        if not any(item.get_closest_marker(tier) for tier in TIERS):
            item.add_marker(getattr(pytest.mark, FILE_TIERS.get(item.path.name, "unit")))
