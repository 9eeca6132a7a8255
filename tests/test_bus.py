"""The Zenoh bus with real processes on 127.0.0.1: keys, codecs, pub/sub, config hand-over, liveliness."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh
from conftest import HELPERS, publish_until, read_line, reap, start_child

from testbed.transport import bus as busmod
from testbed.transport.bus import (
    AliveSet,
    Bus,
    BusError,
    alive_key,
    client_config,
    ctl_key,
    decode,
    encode,
    endpoint,
    free_port,
    key,
    router_config,
    topic_of,
)

# Every test here that starts a process must leave none behind (the `router` fixture is conftest's).
pytestmark = pytest.mark.usefixtures("no_leftover_processes")


def start(*args: str, stdin: int = subprocess.DEVNULL) -> subprocess.Popen:
    return start_child([sys.executable, str(HELPERS / "bus_child.py"), *args], stdin=stdin)


def test_key_mapping():
    assert key("r1", "/robots/wet0/uwb") == "wetbed/r1/robots/wet0/uwb"
    assert key("r1", "/plan") == "wetbed/r1/plan"
    assert key("r1", "/robots/*/uwb") == "wetbed/r1/robots/*/uwb"
    assert topic_of("r1", "wetbed/r1/robots/wet0/uwb") == "/robots/wet0/uwb"
    assert topic_of("r1", zenoh.KeyExpr("wetbed/r1/plan")) == "/plan"
    for topic in ["/truth/nc3/pose", "/harvesters/energy", "/events"]:
        assert topic_of("run-7", key("run-7", topic)) == topic
    assert ctl_key("r1", "config/nc0") == "wetbed/r1/ctl/config/nc0"
    assert alive_key("r1", "wet0") == "wetbed/r1/alive/wet0"
    for bad in ["robots/x", "/a/", "/a//b", ""]:
        with pytest.raises(BusError):
            key("r1", bad)
    for bad_run in ["", "a/b", "a*", "a b", "$x"]:
        with pytest.raises(BusError):
            key(bad_run, "/plan")
    with pytest.raises(BusError):
        topic_of("r1", "wetbed/r2/plan")


def test_codecs():
    msg = {"stamp_local_s": 1.25, "x_m": -0.5, "outlier": False, "cov_xy": [[1, 0], [0, 1]], "id": "nc0"}
    data = encode(msg)
    assert isinstance(data, bytes) and b" " not in data
    assert decode(data) == msg
    assert decode(zenoh.ZBytes(data)) == msg


def test_configs_are_explicit_and_loopback():
    port = free_port()
    assert endpoint(port) == f"tcp/127.0.0.1:{port}"
    conf = router_config([endpoint(port)])

    def get(key: str):
        return json.loads(conf.get_json(key))

    assert get("mode") == "router"
    assert get("listen/endpoints") == [f"tcp/127.0.0.1:{port}"]
    assert get("scouting/multicast/enabled") is False and get("scouting/gossip/enabled") is False
    assert get("transport/link/tx/lease") == 1000 and get("transport/link/tx/keep_alive") == 4
    assert get("transport/unicast/open_timeout") == 1000 and get("scouting/delay") == 0
    assert json.loads(router_config().get_json("listen/endpoints"))[0].startswith("tcp/127.0.0.1:")
    client = client_config(["tcp/127.0.0.1:7447"])
    assert json.loads(client.get_json("mode")) == "client"
    assert json.loads(client.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(client.get_json("transport/link/tx/lease")) == 1000
    with pytest.raises(BusError):
        client_config([])


def test_pubsub_between_processes_through_the_router(router):
    """A client in this process and a client in another process talk through the router, both ways."""
    alive = AliveSet(router)
    echo = start("echo", router.listen[0], "t")
    try:
        assert alive.wait_for(["echo"], 10.0) == set()
        got: list[tuple[str, dict]] = []
        probed, done = threading.Event(), threading.Event()

        def on_pong(topic: str, msg: dict) -> None:
            if msg.get("probe"):
                probed.set()
                return
            got.append((topic, msg))
            if len(got) == 50:
                done.set()

        with Bus.client("t", router.listen) as me:
            me.subscribe("/pong", on_pong)
            # Our subscription has reached the router once a probe comes back through the echo; the
            # probes were all sent before the numbered messages, so they all come back before them.
            assert publish_until(lambda: me.publish("/ping", {"probe": True}), probed), "no probe came back"
            for i in range(50):
                me.publish("/ping", {"i": i, "x_m": i * 0.5})
            assert done.wait(5.0), f"only {len(got)} of 50 came back"
        assert [t for t, _ in got] == ["/pong"] * 50
        assert [m["i"] for _, m in got] == list(range(50))  # reliable and in order on loopback
        assert got[7][1] == {"i": 7, "x_m": 3.5}
    finally:
        reap(echo)


def test_wildcard_subscription_reports_topics(router):
    seen: list[str] = []
    probed, three = threading.Event(), threading.Event()

    def on_uwb(topic: str, msg: dict) -> None:
        if msg.get("probe"):
            probed.set()
            return
        seen.append(topic)
        if len(seen) == 3:
            three.set()

    router.subscribe("/robots/*/uwb", on_uwb)
    with Bus.client("t", router.listen) as robot:
        # The client publishes into the router's subscription once it has learnt of it.
        assert publish_until(lambda: robot.publish("/robots/probe/uwb", {"probe": True}), probed)
        # Not matched; sent first, so that it would come before the third match if it were.
        robot.publish("/robots/wet0/cmd_vel", {"v_mps": 0.1})
        for rid in ["wet0", "nc0", "nc1"]:
            robot.publish(f"/robots/{rid}/uwb", {"x_m": 1.0})
        assert three.wait(3.0), seen
    assert sorted(seen) == ["/robots/nc0/uwb", "/robots/nc1/uwb", "/robots/wet0/uwb"]


def test_config_hand_over_to_another_process(router):
    asked: list[str] = []

    def config(path: str, request: dict | None) -> dict | None:
        asked.append(path)
        rid = path.split("/")[-1]
        return {"id": rid, "role": "noncooperative", "seed": 3} if rid.startswith("nc") else None

    router.queryable("config/*", config)
    agent = start("config", router.listen[0], "t", "nc1")
    try:
        assert json.loads(read_line(agent.stdout)) == {"id": "nc1", "role": "noncooperative", "seed": 3}
        assert agent.wait(timeout=5) == 0
    finally:
        reap(agent)
    assert asked == ["config/nc1"]


def test_get_times_out_to_none_and_handler_errors_raise(router):
    def failing(path: str, request: dict | None) -> dict:
        raise KeyError(request["id"])

    router.queryable("start", failing)
    router.queryable("echo", lambda path, request: {"path": path, "request": request})
    with Bus.client("t", router.listen) as agent:
        assert agent.get("echo", request={"id": "wet0"}) == {"path": "echo", "request": {"id": "wet0"}}
        t0 = time.monotonic()
        assert agent.get("config/nobody", timeout_s=0.3) is None
        assert time.monotonic() - t0 < 1.0
        with pytest.raises(BusError, match="KeyError"):
            agent.get("start", request={"id": "x"})
        # A handler slower than the asker's timeout: Zenoh answers with its own (non-JSON) error.
        # (The sleep is the slowness under test.)
        router.queryable("slow", lambda path, request: time.sleep(0.6) or {"late": True})
        assert agent.get("slow", timeout_s=0.2) is None


def test_liveliness_appears_and_goes_on_close_kill_and_hang(router):
    """The token of a process goes when it closes, at once when it is killed, and after ~1 s when it hangs."""
    events: list[tuple[float, str, bool]] = []  # stamped as each change arrives
    changed = threading.Condition()

    def on_change(name: str, alive: bool) -> None:
        with changed:
            events.append((time.monotonic(), name, alive))
            changed.notify_all()

    router.watch_alive(on_change)
    alive = AliveSet(router)
    names = ["closer", "killed", "hung"]
    procs = {n: start("alive", router.listen[0], "t", n, stdin=subprocess.PIPE) for n in names}
    try:
        assert alive.wait_for(names, 10.0) == set()
        assert router.alive_names() >= set(names)
        acted = {"closer": time.monotonic()}
        procs["closer"].stdin.write("bye\n")
        procs["closer"].stdin.flush()
        acted["killed"] = time.monotonic()
        procs["killed"].kill()
        acted["hung"] = time.monotonic()
        os.kill(procs["hung"].pid, signal.SIGSTOP)

        def gone() -> dict[str, float]:
            return {n: t - acted[n] for t, n, a in events if not a and n in acted}

        with changed:
            changed.wait_for(lambda: set(gone()) == set(names), 4.0)
            gone_after = gone()
        assert set(gone_after) == set(names), f"not reported gone: {set(names) - set(gone_after)}"
        assert sorted(alive.wait_lost(1.0, names)) == sorted(names)
        assert gone_after["closer"] < 1.0  # a clean exit undeclares at once (plus the child's own exit)
        assert gone_after["killed"] < 0.5
        assert 0.5 < gone_after["hung"] < 2.5  # the router's lease of 1 s, keep-alives every 250 ms
        assert procs["closer"].wait(timeout=5) == 0
        assert "hung" not in router.alive_names(timeout_s=0.3)
    finally:
        reap(*procs.values())


@pytest.mark.parametrize("mode, status", [("exit-normal", 0), ("exit-raise", 1)])
def test_a_bus_with_callbacks_never_hangs_interpreter_exit(router, mode, status):
    child = start(mode, router.listen[0], "t")
    try:
        assert read_line(child.stdout) == "up"
        t0 = time.monotonic()
        assert child.wait(timeout=5) == status
        assert time.monotonic() - t0 < 2.0
    finally:
        reap(child)


def test_a_forgotten_bus_is_closed_at_exit():
    # zenoh-python joins a non-daemon callback thread at exit: without the pre-join hook this hangs.
    code = ("from testbed.transport.bus import Bus\n"
            "bus = Bus.router('forgot')\n"
            "bus.subscribe('/**', lambda t, m: None)\n"
            "bus.declare_alive('me')\n"
            "print('end of script', flush=True)\n")
    child = start_child([sys.executable, "-c", code])
    try:
        assert read_line(child.stdout, 30.0) == "end of script"
        t0 = time.monotonic()  # from here on the interpreter only has to exit
        assert child.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 2.0
    finally:
        reap(child)


def test_close_is_idempotent_and_survives_exceptions():
    with pytest.raises(RuntimeError), Bus.router("t2") as bus:
        bus.subscribe("/x", lambda t, m: None)
        raise RuntimeError("boom")
    assert bus.closed and bus not in busmod._open_buses
    bus.close()


def test_unreachable_router_or_busy_port_is_a_clear_error(router):
    t0 = time.monotonic()
    with pytest.raises(BusError, match=r"could not connect to tcp/127\.0\.0\.1:\d+"):
        Bus.client("t", endpoint(free_port()), timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0
    with pytest.raises(BusError, match="could not listen on"):
        Bus.router("t", router.listen)


def test_client_started_before_its_router_connects_once_the_router_listens():
    port = free_port()
    opened: list[Bus] = []
    failed: list[BaseException] = []

    def connect() -> None:
        try:
            opened.append(Bus.client("t", endpoint(port), timeout_s=10.0))
        except BaseException as exc:  # noqa: BLE001 -- reported by the assertions below
            failed.append(exc)

    client = threading.Thread(target=connect)
    client.start()
    # The behaviour under test is a span of time: for 0.7 s with nothing listening, the client
    # neither connects nor gives up (the join returns early only if it does either).
    client.join(timeout=0.7)
    assert client.is_alive() and not opened and not failed, failed
    with Bus.router("t", [endpoint(port)]) as late_router:
        client.join(timeout=10.0)
        assert opened, f"the client did not connect to a router that came up late: {failed}"
        with opened[0] as bus:
            got = threading.Event()
            late_router.subscribe("/ping", lambda topic, msg: got.set())
            assert publish_until(lambda: bus.publish("/ping", {"n": 1}), got, 5.0)


def test_router_listens_on_the_port_the_system_gives_it_at_the_bind():
    # Port 0 at the bind and the real port read back: no moment in which another process could take
    # the port between choosing it and listening on it.
    with Bus.router("t") as a, Bus.router("t") as b:
        addresses = [busmod.tcp_address(bus.listen[0]) for bus in (a, b)]
        assert all(address is not None and address[0] == "127.0.0.1" and address[1] > 0 for address in addresses)
        assert addresses[0] != addresses[1] and a.local_endpoint() == a.listen[0]
        with Bus.client("t", a.local_endpoint(), timeout_s=5.0) as client:
            assert client.has_router()


def test_a_router_on_every_address_is_reached_on_127_0_0_1():
    with Bus.router("t", ["tcp/0.0.0.0:0"]) as bus:
        local = bus.local_endpoint()
        assert local.startswith("tcp/127.0.0.1:") and not local.endswith(":0")
        with Bus.client("t", local, timeout_s=5.0) as client:
            assert client.has_router()


def test_refuses_tells_a_dead_router_from_a_live_one(router):
    assert not busmod.refuses(router.listen)
    assert busmod.refuses([endpoint(free_port())])
    assert not busmod.refuses(["udp/127.0.0.1:7447"])  # not TCP: nothing can be concluded
