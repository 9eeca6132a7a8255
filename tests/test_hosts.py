"""Robots on another host: two network namespaces joined by a veth pair (made and removed here, with
addresses only inside them); the orchestrator, router and physics server in one, every robot's process
started with `wetbed agent --connect` in the other; and `wetbed doctor` from the robots' host."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import small_scenario

from testbed.config.scenario import to_toml

pytestmark = pytest.mark.process

HOST_A, HOST_B = "10.231.77.1", "10.231.77.2"  # on the veth pair only, inside the two namespaces


@dataclass(frozen=True)
class Hosts:
    """Two network namespaces, `a` and `b`, reaching each other at HOST_A and HOST_B."""

    a: str
    b: str

    def command(self, ns: str, args: list[str]) -> list[str]:
        """`args` run inside namespace `ns`."""
        return ["ip", "netns", "exec", ns, *args]


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=False)


@contextmanager
def two_hosts() -> Iterator[Hosts]:
    """Namespaces wb<tag>a and wb<tag>b, a veth pair between them, loopback up in each; all removed after."""
    tag = uuid.uuid4().hex[:6]
    a, b = f"wb{tag}a", f"wb{tag}b"
    made: list[str] = []
    try:
        for ns in (a, b):
            done = _ip("netns", "add", ns)
            if done.returncode != 0:
                pytest.skip(f"cannot make a network namespace here (`ip netns add`: {done.stderr.strip()}); "
                            "the test needs root or CAP_NET_ADMIN")
            made.append(ns)
        steps = [("link", "add", f"v{tag}a", "type", "veth", "peer", "name", f"v{tag}b"),
                 ("link", "set", f"v{tag}a", "netns", a), ("link", "set", f"v{tag}b", "netns", b),
                 ("-n", a, "addr", "add", f"{HOST_A}/30", "dev", f"v{tag}a"),
                 ("-n", b, "addr", "add", f"{HOST_B}/30", "dev", f"v{tag}b")]
        steps += [("-n", ns, "link", "set", dev, "up") for ns, dev in ((a, "lo"), (b, "lo"), (a, f"v{tag}a"),
                                                                        (b, f"v{tag}b"))]
        for step in steps:
            done = _ip(*step)
            assert done.returncode == 0, f"ip {' '.join(step)}: {done.stderr}"
        yield Hosts(a, b)
    finally:
        for ns in made:  # the veth pair goes with its namespaces
            _ip("netns", "del", ns)


@pytest.fixture
def hosts(no_leftover_processes) -> Iterator[Hosts]:
    if sys.platform != "linux" or not Path("/usr/sbin/ip").exists() and not Path("/sbin/ip").exists():
        pytest.skip("network namespaces need Linux and iproute2's `ip`")
    with two_hosts() as h:
        yield h


def _start(command: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kw)


def _stop(*processes: subprocess.Popen) -> None:
    for p in processes:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _announced(orchestrator: subprocess.Popen, robots: int) -> list[list[str]]:
    """The `wetbed agent ...` commands the run prints for its external robots, read from its stderr."""
    commands: list[list[str]] = []
    assert orchestrator.stderr is not None
    for line in orchestrator.stderr:
        found = re.search(r"wetbed agent (.*)$", line.strip())
        if found:
            commands.append(found.group(1).split())
            if len(commands) == robots:
                return commands
    raise AssertionError(f"the run ended before announcing its robots (exit {orchestrator.wait()})")


def test_robots_on_another_host_complete_a_round(hosts, tmp_path):
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(small_scenario("hosts", noncooperative=2)))
    report = tmp_path / "report.json"
    orchestrator = _start(hosts.command(hosts.a, [
        sys.executable, "-m", "testbed", "run", str(scenario), "--mode", "distributed", "--seed", "1",
        "--external", "wet0,nc0,nc1", "--listen", f"tcp/{HOST_A}:0", "--report", str(report),
        "--log", str(tmp_path / "run.mcap")]))
    robots: list[subprocess.Popen] = []
    try:
        announced = _announced(orchestrator, 3)
        connect, run = (announced[0][announced[0].index(flag) + 1] for flag in ("--connect", "--run"))
        _doctor_sees_the_run(hosts, connect, run)
        for args in announced:
            assert f"tcp/{HOST_A}:" in " ".join(args)  # where the other host reaches the router
            robots.append(_start(hosts.command(hosts.b, [sys.executable, "-m", "testbed", "agent", *args])))
        _, err = orchestrator.communicate(timeout=300)
        assert orchestrator.returncode == 0, err
        for robot in robots:
            robot.wait(timeout=30)
            assert robot.returncode == 0, robot.stderr.read() if robot.stderr else ""
    finally:
        _stop(orchestrator, *robots)
    entry = json.loads(report.read_text())["rounds"][0]
    assert entry["completed"] and all(entry["satisfied"]), entry
    assert entry["collisions"]["wet_robot"] == 0


def _doctor(hosts: Hosts, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(hosts.command(hosts.b, [sys.executable, "-m", "testbed", "doctor", *args]),
                          capture_output=True, text=True, timeout=120, check=False)


def _doctor_sees_the_run(hosts: Hosts, connect: str, run: str) -> None:
    """From the robots' host: every check fine for the run; a wrong run and a wrong port said in words."""
    fine = _doctor(hosts, "--connect", connect, "--run", run, "--pings", "5")
    assert fine.returncode == 0, fine.stdout + fine.stderr
    for check in ("router", "zenoh", "run", "latency", "clock"):
        assert re.search(rf"\[ok\] {check}\b", fine.stdout), fine.stdout
    assert "physics" in fine.stdout and "round trip to the physics server" in fine.stdout
    wrong = _doctor(hosts, "--connect", connect, "--run", "no-such-run")
    assert wrong.returncode == 1 and f"run no-such-run is not at this router; runs there: {run}" in wrong.stdout
    port = int(connect.rsplit(":", 1)[1])
    closed = _doctor(hosts, "--connect", f"tcp/{HOST_A}:{port + 1 if port < 65535 else port - 1}")
    assert closed.returncode == 1 and "refuses connections: nothing listens there" in closed.stdout
