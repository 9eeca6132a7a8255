"""Bus benchmark: Zenoh latency, throughput and failure detection between OS processes on 127.0.0.1.

The topology of distributed mode: this process holds the router session (the orchestrator); robots and
the physics server are client processes. Figures, for small JSON messages (a UWB fix, 79 bytes):

- round-trip latency, median and 99th percentile, router <-> client and client -> router -> client
  (the physics server <-> robot path), with the JSON encode/decode in Python included;
- throughput: one client process publishes as fast as it can, another client counts what arrives;
  declared publisher against session.put;
- detection: how long after SIGKILL, SIGSTOP (a hang) and a clean exit of a client its liveliness
  token disappears at the router.

Run from the repository root: .venv/bin/python -m benchmarks.bus [--pings 2000] [--messages 50000]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from testbed.transport.bus import AliveSet, Bus, encode, key

ROOT = Path(__file__).resolve().parents[1]
RUN = "bench"
FIX = {"stamp_local_s": 12.345678, "x_m": 3.14159, "y_m": 2.71828, "outlier": False, "seq": 0}


def child_main(role: str, connect: str, count: int) -> None:
    """The client side: `echo` answers /ping on /pong; `blast` and `blast-put` publish /fix `count` times."""
    with Bus.client(RUN, connect) as bus:
        if role == "echo":
            bus.subscribe("/ping", lambda topic, msg: bus.publish("/pong", msg))
            bus.declare_alive("echo")
            time.sleep(3600)
        elif role == "idle":
            bus.declare_alive(f"idle{os.getpid()}")
            time.sleep(3600)
        else:
            bus.declare_alive("blaster")
            sys.stdin.readline()  # go
            put = bus.session.put
            k = key(RUN, "/fix")
            t0 = time.perf_counter()
            for i in range(count):
                FIX["seq"] = i
                if role == "blast":
                    bus.publish("/fix", FIX)
                else:
                    put(k, encode(FIX))
            bus.publish("/fix_done", {"n": count, "send_s": time.perf_counter() - t0})
            time.sleep(3600)


def spawn_child(role: str, connect: str, count: int = 0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "benchmarks.bus", "--child", role, connect, str(count)],
                            cwd=ROOT, stdin=subprocess.PIPE, text=True)


def end(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
        p.wait()


def latency(pinger: Bus, n: int) -> list[float]:
    """Round trips of n pings, one at a time, in milliseconds."""
    got = threading.Event()
    pinger.subscribe("/pong", lambda topic, msg: got.set())
    time.sleep(0.2)
    rtts = []
    for i in range(n + 50):
        got.clear()
        t0 = time.perf_counter()
        pinger.publish("/ping", {**FIX, "seq": i})
        if not got.wait(2.0):
            raise RuntimeError("a ping was lost")
        if i >= 50:  # warm-up
            rtts.append((time.perf_counter() - t0) * 1e3)
    return rtts


def throughput(router: Bus, alive: AliveSet, role: str, count: int) -> tuple[float, float, int]:
    """(sent/s, received/s, received) for `count` messages from one client process to another."""
    received = 0
    first = last = 0.0
    done: dict = {}
    finished = threading.Event()

    def on_fix(topic: str, msg: dict) -> None:
        nonlocal received, first, last
        last = time.perf_counter()
        if received == 0:
            first = last
        received += 1

    def on_done(topic: str, msg: dict) -> None:
        done.update(msg)
        finished.set()

    with Bus.client(RUN, router.listen) as counter:
        counter.subscribe("/fix", on_fix)
        counter.subscribe("/fix_done", on_done)
        blaster = spawn_child(role, router.listen[0], count)
        try:
            if alive.wait_for(["blaster"], 10.0):
                raise RuntimeError("the blaster did not come up")
            time.sleep(0.2)
            blaster.stdin.write("go\n")
            blaster.stdin.flush()
            if not finished.wait(120.0):
                raise RuntimeError("the blaster did not finish")
            time.sleep(0.5)  # stragglers
        finally:
            end(blaster)
            alive.lost.clear()
    span = max(last - first, 1e-9)
    return done["n"] / done["send_s"], received / span, received


def detection(router: Bus, alive: AliveSet, how: str) -> float:
    """Seconds from killing, stopping or cleanly ending a client to its token's disappearance."""
    before = set(alive.alive)
    child = spawn_child("idle", router.listen[0])
    try:
        deadline = time.monotonic() + 10.0
        while not (alive.alive - before) and time.monotonic() < deadline:
            time.sleep(0.005)
        [name] = alive.alive - before
        alive.lost.clear()
        t0 = time.perf_counter()
        os.kill(child.pid, {"sigkill": signal.SIGKILL, "sigstop": signal.SIGSTOP, "sigterm": signal.SIGTERM}[how])
        while name not in alive.lost:
            alive.wait_lost(5.0)
            if time.perf_counter() - t0 > 10.0:
                raise RuntimeError(f"{how}: the token stayed")
        return time.perf_counter() - t0
    finally:
        end(child)


def pct(values: list[float], q: float) -> float:
    return sorted(values)[min(len(values) - 1, int(q * len(values)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pings", type=int, default=2000)
    parser.add_argument("--messages", type=int, default=50000)
    parser.add_argument("--repeats", type=int, default=5, help="detection trials per kind")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child_main(args.child[0], args.child[1], int(args.child[2]))
        return
    print(f"# bus benchmark: eclipse-zenoh {importlib.metadata.version('eclipse-zenoh')},"
          f" Python {platform.python_version()}, {os.cpu_count()} cores, {len(encode(FIX))}-byte JSON")
    with Bus.router(RUN) as router:
        alive = AliveSet(router)
        echo = spawn_child("echo", router.listen[0])
        try:
            if alive.wait_for(["echo"], 10.0):
                raise RuntimeError("the echo client did not come up")
            rtts = latency(router, args.pings)
            print(f"round trip router <-> client:          median {statistics.median(rtts):.3f} ms, "
                  f"p99 {pct(rtts, 0.99):.3f} ms ({len(rtts)} pings)")
            with Bus.client(RUN, router.listen) as me:
                rtts = latency(me, args.pings)
            print(f"round trip client -> router -> client: median {statistics.median(rtts):.3f} ms, "
                  f"p99 {pct(rtts, 0.99):.3f} ms ({len(rtts)} pings)")
        finally:
            end(echo)
            alive.lost.clear()
        for role, label in [("blast", "declared publisher"), ("blast-put", "session.put")]:
            sent, got, n = throughput(router, alive, role, args.messages)
            print(f"throughput client -> client, {label:18s}: sent {sent:,.0f} msg/s, "
                  f"received {got:,.0f} msg/s, {n}/{args.messages} delivered")
        for how in ["sigkill", "sigstop", "sigterm"]:
            times = [detection(router, alive, how) for _ in range(args.repeats)]
            print(f"token gone after {how:7s}: median {statistics.median(times) * 1e3:.0f} ms, "
                  f"max {max(times) * 1e3:.0f} ms ({args.repeats} trials)")


if __name__ == "__main__":
    main()
