"""Shared fixtures: the contract schemas and the paper scenario."""

import inspect
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
    "test_regions.py": "process", "test_recorder.py": "process", "test_liveness.py": "process",
    "test_centralized.py": "e2e", "test_cli.py": "e2e", "test_compat.py": "e2e", "test_examples.py": "e2e",
    "test_hil_compare.py": "e2e", "test_replay.py": "e2e",
    "test_scenario_fuzz.py": "unit",  # its few `wetbed plan` runs are marked e2e
}


# Files whose every test runs Zenoh processes although not of the process tier (whole commands).
ZENOH_FILES = {"test_sweep.py", "test_hosts.py", "test_live.py"}
ZENOH_WORDS = ("distributed", "zenoh", "bus.", "--connect", "external")


def pytest_collection_modifyitems(items):
    """Give every test exactly one tier; put the tests that run Zenoh processes in one xdist group."""
    for item in items:
        if not any(item.get_closest_marker(tier) for tier in TIERS):
            item.add_marker(getattr(pytest.mark, FILE_TIERS.get(item.path.name, "unit")))
        if runs_zenoh_processes(item):
            item.add_marker(pytest.mark.xdist_group("zenoh"))


def runs_zenoh_processes(item: pytest.Item) -> bool:
    """Whether a test runs a distributed round or other Zenoh processes (by its tier, file or words).

    `make test` runs the suite on two workers (pytest-xdist, `--dist loadgroup`): these run one at a
    time on one of them, as a user's machine runs one round at a time, beside the other tests; two
    rounds of a dozen processes each on two cores would starve each other's leases."""
    if item.get_closest_marker("process") is not None or item.path.name in ZENOH_FILES:
        return True
    function = getattr(item, "function", None)
    text = item.name + (inspect.getsource(function) if function is not None else "")
    return any(word in text.lower() for word in ZENOH_WORDS)


# --- Helpers shared by the test files: `from conftest import wetbed, wait_until, ...` ---------------

HELPERS = ROOT / "tests" / "helpers"  # the tests' own child programs (bus_child.py, parent.py)
SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]  # a child that does nothing until stopped


def wetbed(*args: Any, cwd: str | Path | None = None, timeout: float = 300,
           env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Run `wetbed ARGS...` as a user would (`python -m testbed` on this interpreter); text output captured."""
    return subprocess.run([sys.executable, "-m", "testbed", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout, check=False)


def small_scenario(name: str, *, seed: int | None = None, noncooperative: int = 2, **tables: Any) -> dict:
    """The small 5 m x 5 m scenario the end-to-end tests share (four harvesters in two pairs), as a fresh
    dict for `scenario_from_dict` or `to_toml`; `tables` replace or add whole tables (`testbed={...}`)."""
    data: dict[str, Any] = {"name": name}
    if seed is not None:
        data["seed"] = seed
    data.update({
        "area": {"size_m": [5.0, 5.0]},
        "wet_robot": {"start": [0.5, 0.5]},
        "harvesters": {"positions": [[1.5, 2.0], [1.8, 2.3], [3.8, 3.9], [4.0, 3.5]]},
    })
    data["noncooperative"] = {"count": noncooperative}
    data["planner"] = {"search_kicks": 2}
    data.update(tables)
    return data


def wait_until(predicate: Callable[[], Any], timeout_s: float, interval_s: float = 0.01) -> Any:
    """Poll `predicate` until it is true or `timeout_s` has passed; its last value (assert on it).

    Only for conditions nothing signals (a file growing, a process leaving /proc); where the code
    offers a readiness signal (a liveliness token, a message, a line a child prints), wait on that."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(interval_s)


def publish_until(publish: Callable[[], None], heard: threading.Event | Callable[[], Any],
                  timeout_s: float = 5.0, interval_s: float = 0.02) -> bool:
    """Publish again and again until the subscriber has heard one (a fresh subscription reaches the
    router, and a publisher learns of it, some milliseconds after it is declared); whether it was heard."""
    is_set = heard.is_set if isinstance(heard, threading.Event) else heard
    deadline = time.monotonic() + timeout_s
    while not is_set():
        if time.monotonic() >= deadline:
            return False
        publish()
        if isinstance(heard, threading.Event):
            heard.wait(interval_s)
        else:
            time.sleep(interval_s)
    return True


def start_child(argv: list[str], stdin: int = subprocess.DEVNULL, stderr: int | None = None) -> subprocess.Popen:
    """A helper process of the test itself (not under test), in its own session like a terminal's job,
    its stdout a text pipe to read with `read_line`."""
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stdin=stdin, stderr=stderr, text=True,
                            start_new_session=True, cwd=ROOT, preexec_fn=default_sigint)  # noqa: PLW1509


def read_line(stream, timeout_s: float = 10.0) -> str:
    """The next line a child prints on `stream` (stripped); fails if none comes within `timeout_s`.

    Reads the pipe byte by byte past Python's buffer, so that a second line that came with the first
    is not left in a buffer `select` cannot see."""
    fd = stream.fileno()
    deadline = time.monotonic() + timeout_s
    data = b""
    while not data.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        assert ready, f"the child printed no line within {timeout_s:g} s (so far {data!r})"
        byte = os.read(fd, 1)
        assert byte, f"the child closed its output (after {data!r})"
        data += byte
    return data.decode().strip()


def reap(*procs: subprocess.Popen) -> None:
    """Kill (stopped ones too) and wait for the test's own helper processes."""
    for p in procs:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
        p.wait()


def alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie (read from /proc, independently of the code under test)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat[stat.rindex(b")") + 2:][:1] not in (b"Z", b"X")


def wait_gone(pids: list[int], timeout_s: float) -> bool:
    """Wait until none of `pids` runs (a bounded poll of /proc: an exit nobody signals to us); whether so."""
    return wait_until(lambda: not any(alive(p) for p in pids), timeout_s)


TAG_VARIABLE = "WETBED_TEST_TAG"
LEFTOVER_GRACE_S = 3.0  # how long a test's processes may take to go after it


def tagged_processes(tag: str) -> list[int]:
    """The running processes (not zombies) whose environment carries `WETBED_TEST_TAG=tag`."""
    needle = f"{TAG_VARIABLE}={tag}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != os.getpid():
            try:
                environ = Path(f"/proc/{entry}/environ").read_bytes()
            except OSError:  # gone meanwhile, or another user's
                continue
            if needle in environ.split(b"\0") and alive(int(entry)):
                found.append(int(entry))
    return found


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return "?"


@pytest.fixture
def no_leftover_processes(monkeypatch):
    """Fail the test if a process it started, directly or further down, outlives it.

    Every process started during the test inherits a tag in its environment (unless given an
    environment of its own); after the test, one still running with the tag is an orphan. It has
    `LEFTOVER_GRACE_S` to go (children die with their parents within 2 s by contract), is then killed
    (by pid) so that it does not linger, and the test fails naming it."""
    tag = uuid.uuid4().hex
    monkeypatch.setenv(TAG_VARIABLE, tag)
    yield tag
    if wait_until(lambda: not tagged_processes(tag), LEFTOVER_GRACE_S, interval_s=0.05):
        return
    left = {pid: _cmdline(pid) for pid in tagged_processes(tag)}
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    pytest.fail(f"processes outlived the test by {LEFTOVER_GRACE_S:g} s: {left}")



@pytest.fixture
def router():
    """A router session of run "t" on a free loopback port, closed after the test."""
    from testbed.transport.bus import Bus

    with Bus.router("t") as bus:
        yield bus
