"""Orchestrator-like parents for the process tests: `parent.py MODE [ARG]`; each prints one JSON line.

Modes:
  orphans DIR    spawn two children (one ignores SIGTERM) with `spawn`, print their pids once both are
                 ready, and sleep, no supervisor (DIR takes the stubborn child's log)
  supervise DIR  the same inside a Supervisor; print the exit statuses once it has stopped them
  family [leave]  a child that starts a grandchild in its own process group (no `spawn`), then sleeps
                  (or exits at once, with `leave`, leaving the grandchild behind in the group)
  stubborn     ignore SIGTERM, print "[]", then sleep
  router RUN   hold a router session of run RUN with the orchestrator's liveliness token, print its endpoint

Each then sleeps to stay up (or hang) until the test signals it: that is its behaviour.
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from testbed.transport.bus import ORCHESTRATOR, Bus
from testbed.transport.processes import Supervisor, spawn

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]
STUBBORN = [sys.executable, __file__, "stubborn"]


def wait_ready(log: Path, timeout_s: float = 10.0) -> None:
    """Wait until the stubborn child has printed, so that it ignores SIGTERM from here on.

    A bounded poll of its log file (it writes there, not to a pipe of ours); never goes on without it."""
    deadline = time.monotonic() + timeout_s
    while not (log.exists() and log.read_text()):
        if time.monotonic() >= deadline:
            raise SystemExit(f"the stubborn child wrote nothing to {log} within {timeout_s:g} s")
        time.sleep(0.01)


def main() -> None:
    mode, *rest = sys.argv[1:]
    if mode == "orphans":
        children = [spawn(SLEEPER, "sleeper"), spawn(STUBBORN, "stubborn", log_path=Path(rest[0]) / "o.log")]
        wait_ready(Path(rest[0]) / "o.log")
        print(json.dumps([c.pid for c in children]), flush=True)
        time.sleep(60)
    elif mode == "supervise":
        try:
            with Supervisor(grace_s=0.5) as sup:
                log = Path(rest[0]) / "s.log"
                children = [sup.spawn(SLEEPER, "sleeper"), sup.spawn(STUBBORN, "stubborn", log_path=log)]
                wait_ready(log)
                print(json.dumps([c.pid for c in children]), flush=True)
                time.sleep(60)
        finally:
            # Reached after the supervisor stopped its children, on SystemExit and KeyboardInterrupt too.
            print(json.dumps(sup.poll()), flush=True)
    elif mode == "family":
        grandchild = subprocess.Popen(SLEEPER)
        print(json.dumps([grandchild.pid]), flush=True)
        if not rest:
            time.sleep(60)
    elif mode == "stubborn":
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(json.dumps([]), flush=True)
        time.sleep(60)
    elif mode == "router":
        with Bus.router(rest[0]) as bus:
            bus.declare_alive(ORCHESTRATOR)
            print(json.dumps(bus.listen), flush=True)
            time.sleep(60)
    else:
        raise SystemExit(f"unknown mode {mode!r}")


if __name__ == "__main__":
    main()
