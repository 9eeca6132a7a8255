"""`wetbed doctor`: a robot host's view of a run: the router reachable, the runs there, the round trip to
the physics server and this host's clock against its, each said in words with what to do."""

from __future__ import annotations

import socket
import statistics
import time
from dataclasses import dataclass

from planner.errors import BadInputError
from testbed.transport.bus import Bus, BusError, tcp_address

PINGS = 20
RTT_FINE_S = 0.005  # a LAN's round trip; beyond RTT_SLOW_S the robots' view of time lags visibly
RTT_SLOW_S = 0.030
OFFSET_FINE_S = 0.050
PHYSICS = "physics"


@dataclass(frozen=True)
class Finding:
    """One check: what was checked, whether it is fine, and what it found, in words."""

    check: str
    ok: bool
    says: str


def diagnose(connect: str, run: str | None = None, *, pings: int = PINGS, timeout_s: float = 5.0) -> list[Finding]:
    """The checks in order; each stops the next where they depend on it (no router, no run)."""
    address = tcp_address(connect)
    if address is None:
        raise BadInputError(f"--connect {connect!r}: expected a Zenoh TCP endpoint, tcp/HOST:PORT")
    reach = _tcp(address, timeout_s)
    if not reach.ok:
        return [reach]
    try:
        bus = Bus.client(run or "doctor", connect, timeout_s)
    except BusError as err:
        return [reach, Finding("zenoh", False, f"TCP reaches {address[0]}:{address[1]} but no Zenoh session "
                                                f"opened ({err}): is that port a wetbed run's router?")]
    with bus:
        found = [reach, Finding("zenoh", True, "a Zenoh client session opened through the router")]
        runs = bus.runs_alive(timeout_s=min(timeout_s, 2.0))
        found.append(_runs(runs, run))
        if run is None or run not in runs:
            return found
        if PHYSICS not in runs[run]:
            return [*found, Finding("physics", False, f"run {run} has no physics server alive (only "
                                                      f"{', '.join(sorted(runs[run]))}): it is ending or failed")]
        return [*found, *_timing(bus, pings, timeout_s)]


def _tcp(address: tuple[str, int], timeout_s: float) -> Finding:
    host, port = address
    t0 = time.perf_counter()
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except ConnectionRefusedError:
        return Finding("router", False, f"{host}:{port} refuses connections: nothing listens there. Start the run "
                                        f"with `wetbed run ... --mode distributed --listen tcp/{host}:{port}` "
                                        f"(an address of the run's host that this host reaches)")
    except TimeoutError:
        return Finding("router", False, f"{host}:{port} did not answer within {timeout_s:g} s: a firewall drops "
                                        f"the packets, or this host has no route to {host}")
    except OSError as err:
        return Finding("router", False, f"cannot reach {host}:{port}: {err.strerror or err}")
    return Finding("router", True, f"{host}:{port} accepts TCP connections "
                                   f"(connect took {1000 * (time.perf_counter() - t0):.1f} ms)")


def _runs(runs: dict[str, set[str]], run: str | None) -> Finding:
    listed = "; ".join(f"{name} ({', '.join(sorted(names))})" for name, names in sorted(runs.items()))
    if run is None:
        return Finding("runs", bool(runs), f"runs at this router: {listed}" if runs else
                       "no run is going on at this router (a run's processes declare themselves alive)")
    if run not in runs:
        return Finding("run", False, f"run {run} is not at this router" +
                       (f"; runs there: {listed}" if runs else "; no run is there at all"))
    return Finding("run", True, f"run {run} is there: {', '.join(sorted(runs[run]))} alive")


def _timing(bus: Bus, pings: int, timeout_s: float) -> list[Finding]:
    """Round trips to the physics server's `time` queryable and the clock offset they imply (NTP's estimate:
    its wall clock against the middle of each round trip)."""
    rtts, offsets, speed = [], [], 1.0
    for _ in range(pings):
        w0, t0 = time.time(), time.perf_counter()
        reply = bus.get("time", timeout_s=timeout_s)
        t1, w1 = time.perf_counter(), time.time()
        if reply is None:
            continue
        rtts.append(t1 - t0)
        offsets.append(float(reply["wall_s"]) - (w0 + w1) / 2)
        speed = float(reply.get("speed") or 1.0)  # the asked speed before the round starts, then the achieved
    if not rtts:
        return [Finding("physics", False, f"the physics server did not answer {pings} probes within {timeout_s:g} s "
                                          "each: it is overloaded, or the network drops replies")]
    rtt, offset = statistics.median(rtts), statistics.median(offsets)
    lag = rtt / 2 * speed
    lost = pings - len(rtts)
    return [_rtt_finding(rtt, max(rtts), lag, speed, lost, pings), _offset_finding(offset, rtt)]


def _rtt_finding(rtt: float, worst: float, lag: float, speed: float, lost: int, pings: int) -> Finding:
    says = (f"round trip to the physics server {1000 * rtt:.1f} ms median, {1000 * worst:.1f} ms worst of "
            f"{pings - lost}" + (f" ({lost} unanswered)" if lost else ""))
    if rtt <= RTT_SLOW_S and not lost:
        quality = "fine" if rtt <= RTT_FINE_S else "usable"
        return Finding("latency", True, f"{says}: {quality}. It adds to the scenario's emulated [network] latency; "
                                        f"at speed {speed:g} the robots' view of simulated time lags by about "
                                        f"{1000 * lag:.0f} ms")
    return Finding("latency", False, f"{says}: slow. Every message from this host arrives about "
                                     f"{500 * rtt:.0f} ms late on top of the emulated latency, and at speed "
                                     f"{speed:g} the robots see simulated time {1000 * lag:.0f} ms late: run the "
                                     f"round with --speed 1, or on a faster link")


def _offset_finding(offset: float, rtt: float) -> Finding:
    ahead = "behind" if offset > 0 else "ahead of"
    says = (f"this host's clock is {abs(offset) * 1000:.1f} ms {ahead} the physics server's "
            f"(within ±{rtt * 500:.1f} ms)")
    if abs(offset) <= OFFSET_FINE_S:
        return Finding("clock", True, f"{says}: fine. A round runs on the physics server's simulated clock, "
                                      "so wall clocks only matter for reading logs side by side")
    return Finding("clock", False, f"{says}: synchronise both hosts' clocks (NTP: chrony or systemd-timesyncd). "
                                   "The round itself runs on the simulated clock, but wall-time stamps this host "
                                   "writes (its own logs, its plug-ins' output) will not line up with the run's")
