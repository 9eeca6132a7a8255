"""A Zenoh client process for the bus and process tests: `bus_child.py MODE ENDPOINT RUN [ARG]`.

Modes:
  echo         republish every /ping message on /pong, declare alive "echo" once subscribed
  alive NAME   declare alive NAME, print "up", then exit cleanly at a line on stdin (or sleep)
  config ID    ask ctl/config/ID, print the reply as JSON, exit
  exit-normal  open a Bus with callback subscribers, a queryable and a liveliness watch, then return
  exit-raise   the same, then raise
  watch-parent NAME [APPEAR_S]   print "connected", exit_with_parent(bus, NAME), declare alive "kid",
               print "up", sleep
  watch-others NAME   the same, and print "gone OTHER" for each other token it sees go (before "kid")
  work-parent NAME    watch-parent with a loop that drains a mailbox and uses a resource that leaving
               closes (as the physics server's log), inside leaving_quietly; closing takes 0.5 s

The children sleep where they are to stay up until the test ends them: that is their behaviour.
"""

import json
import sys
import threading
import time

from testbed.transport.bus import Bus
from testbed.transport.processes import exit_with_parent, leaving_quietly


def _busy(bus: Bus) -> None:
    bus.subscribe("/**", lambda topic, msg: None)
    bus.watch_alive(lambda name, alive: None)
    bus.queryable("nothing", lambda path, request: {})
    bus.declare_alive("busy")
    print("up", flush=True)


def _work(bus: Bus, parent: str) -> None:
    resource = {"open": True}
    noticed = threading.Event()

    def close() -> None:  # as the physics server's log: the loop sees it closed while it closes
        resource["open"] = False
        noticed.wait(2.0)
        time.sleep(0.5)

    with leaving_quietly():
        print("connected", flush=True)
        exit_with_parent(bus, parent, appear_s=5.0, on_exit=close)
        box = bus.mailbox("/**")
        bus.declare_alive("kid")
        print("up", flush=True)
        while True:
            box.drain()
            if not resource["open"]:
                noticed.set()
                raise ValueError("the resource is closed")  # what the physics server's recorder raised
            time.sleep(0.001)


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")  # one write: a line from a callback never splits another
    sys.stdout.flush()


def main() -> None:
    mode, connect, run, *rest = sys.argv[1:]
    with Bus.client(run, connect) as bus:
        if mode == "echo":
            bus.subscribe("/ping", lambda topic, msg: bus.publish("/pong", msg))
            bus.declare_alive("echo")
            time.sleep(60)
        elif mode == "alive":
            bus.declare_alive(rest[0])
            print("up", flush=True)
            sys.stdin.readline()
        elif mode == "config":
            print(json.dumps(bus.get(f"config/{rest[0]}", timeout_s=3.0)), flush=True)
        elif mode == "exit-normal":
            _busy(bus)
        elif mode == "exit-raise":
            _busy(bus)
            raise RuntimeError("deliberate failure")
        elif mode in ("watch-parent", "watch-others"):
            print("connected", flush=True)  # exit_with_parent's appear_s counts from here
            exit_with_parent(bus, rest[0], appear_s=float(rest[1]) if len(rest) > 1 else 5.0)
            if mode == "watch-others":
                # Declared before "kid": once the test sees "kid", the router has this watch too.
                bus.watch_alive(lambda name, alive: _say(f"gone {name}") if not alive and name != rest[0] else None)
            bus.declare_alive("kid")
            print("up", flush=True)
            time.sleep(60)
        elif mode == "work-parent":
            _work(bus, rest[0])
        else:
            raise SystemExit(f"unknown mode {mode!r}")


if __name__ == "__main__":
    main()
