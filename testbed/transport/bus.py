"""Zenoh plumbing for distributed mode: session configs, key expressions, JSON codecs and `Bus`.

Topology: the orchestrator holds the one router session; the physics server and every robot are
clients of it. Log topic `/a/b` travels as key `wetbed/<run>/a/b` (CONTRACTS.md), round control
through queryables under `wetbed/<run>/ctl/`, liveliness tokens under `wetbed/<run>/alive/<name>`.

Every session announces a 1 s link lease with a keep-alive every 250 ms. The tokens of a process
disappear within milliseconds when it exits or is killed (the socket closes), and about a second after
it stops as a whole (SIGSTOP, a frozen host), when the router's lease of it runs out; a client sees the
router's tokens go the same way. Keep-alives come from Zenoh's own threads, so a process whose Python
code hangs (a busy loop holding the GIL, a deadlock) keeps its tokens: detect that with a deadline on
the messages it should be sending.

A lease also runs out for a process that is alive but starved of CPU (dozens of processes starting at
once on two cores), and its session then reconnects by itself once it runs again, declaring its tokens
anew: a token that goes is not yet a process that is gone (RECONNECT_GRACE_S).
"""

from __future__ import annotations

import atexit
import json
import logging
import socket
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from typing import Any, Protocol, Self

import zenoh

from planner.errors import FaultError
from testbed.transport import wire

PREFIX = "wetbed"
ORCHESTRATOR = "orchestrator"  # the liveliness name the orchestrator declares; children watch it
LEASE_MS = 1000
KEEP_ALIVE = 4  # keep-alive messages per lease: one every 250 ms
OPEN_TIMEOUT_MS = 1000
CONNECT_TIMEOUT_S = 15.0
# How long a process whose token went with its lease has to come back (its session reconnects by itself
# once it runs again) before it is taken for hung. On two cores with 41 processes starting, a process
# went 2.6 s without running (BENCHMARKS.md, seventh session).
RECONNECT_GRACE_S = 5.0
LOCATORS_TIMEOUT_S = 10.0
MAILBOX_CAPACITY = 10_000

_FORBIDDEN = set("*$#?/ ")
_log = logging.getLogger(__name__)
# RUST_LOG=zenoh=debug (say) shows Zenoh's own log on stderr, in every process of a run.
zenoh.try_init_log_from_env()


class BusError(FaultError):
    """A query was answered with an error, or a key or name is not valid."""


# -- configs -------------------------------------------------------------------------------------

def _config(mode: str, listen: list[str], connect: list[str], connect_timeout_ms: int = 0) -> zenoh.Config:
    conf: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": listen},
        # A client's first connect is tried once by default: dozens of processes starting at once on
        # two cores can miss the router's 1 s handshake window, so a client retries for a while.
        "connect": {"endpoints": connect, "timeout_ms": connect_timeout_ms, "exit_on_failure": True,
                    "retry": {"period_init_ms": 100, "period_max_ms": 250, "period_increase_factor": 2}},
        # Loopback-only by default: no multicast discovery, no gossip of other peers' addresses.
        # delay 0: with nothing to scout, a router's open would still wait the default 500 ms for peers.
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
        "transport": {
            "link": {"tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVE}},
            # A client reconnecting to a hung router sits in a handshake this long, and close() waits
            # for it: the default 10 s made closing a client of a SIGSTOPped router take 10 s and fail.
            "unicast": {"open_timeout": OPEN_TIMEOUT_MS, "accept_timeout": OPEN_TIMEOUT_MS},
        },
    }
    if mode == "router":
        # Read-only, for the router to learn the port the system gave it (`Bus.listen`).
        conf["adminspace"] = {"enabled": True, "permissions": {"read": True, "write": False}}
    return zenoh.Config.from_json5(json.dumps(conf))


def router_config(listen: list[str] | None = None) -> zenoh.Config:
    """A router session's config: listens on `listen` (default port 0 on 127.0.0.1: a port the system
    picks at the bind, so no other process can take it first), no scouting."""
    return _config("router", list(listen) if listen else [endpoint(0)], [])


def client_config(connect: list[str], timeout_s: float = CONNECT_TIMEOUT_S) -> zenoh.Config:
    """A client session's config: connects to `connect` (the orchestrator's router), retrying for
    `timeout_s`; no scouting."""
    if not connect:
        raise BusError("a client needs at least one endpoint to connect to")
    return _config("client", [], list(connect), connect_timeout_ms=max(int(timeout_s * 1000), 0))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests of unreachable endpoints: another
    process may take it before it is used, so a router never listens on one; it binds port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int, host: str = "127.0.0.1") -> str:
    """The Zenoh TCP endpoint `tcp/HOST:PORT`."""
    return f"tcp/{host}:{port}"


def tcp_address(locator: str) -> tuple[str, int] | None:
    """The (host, port) of a `tcp/HOST:PORT` locator (IPv6 hosts in brackets), None for other protocols."""
    proto, _, rest = locator.partition("/")
    host, _, port = rest.split("?", 1)[0].split("#", 1)[0].rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def refuses(locators: Iterable[str], timeout_s: float = 0.2) -> bool:
    """Whether nothing listens at any of these TCP locators any more (each refuses a connection).

    A router that is alive, even stopped or starved, still has its listening socket: the kernel accepts
    for it. A dead one's is closed."""
    addresses = [a for a in map(tcp_address, locators) if a is not None]
    for host, port in addresses:
        try:
            socket.create_connection((host, port), timeout=timeout_s).close()
        except ConnectionRefusedError:
            continue
        except OSError:
            return False  # a timeout or no route: nothing can be concluded
        return False
    return bool(addresses)


# -- keys ----------------------------------------------------------------------------------------

def _check_chunk(what: str, value: str) -> str:
    if not value or _FORBIDDEN & set(value):
        raise BusError(f"{what} {value!r} is not a valid key chunk (non-empty, none of * $ # ? / or space)")
    return value


def run_prefix(run: str) -> str:
    """The key prefix of a run: `wetbed/<run>`."""
    return f"{PREFIX}/{_check_chunk('run name', run)}"


def key(run: str, topic: str) -> str:
    """The Zenoh key of a log topic: `/a/b` -> `wetbed/<run>/a/b` (wildcards `*`, `**` pass through)."""
    if not topic.startswith("/") or topic.endswith("/") or "//" in topic:
        raise BusError(f"topic {topic!r} must look like /a/b")
    return run_prefix(run) + topic


def topic_of(run: str, key_expr: str | zenoh.KeyExpr) -> str:
    """The log topic of a Zenoh key: `wetbed/<run>/a/b` -> `/a/b`."""
    k, prefix = str(key_expr), run_prefix(run) + "/"
    if not k.startswith(prefix):
        raise BusError(f"key {k!r} is not under {prefix!r}")
    return "/" + k[len(prefix):]


def ctl_key(run: str, path: str) -> str:
    """The key of a control queryable: `config/wet0` -> `wetbed/<run>/ctl/config/wet0`."""
    return f"{run_prefix(run)}/ctl/{path.strip('/')}"


def alive_key(run: str, name: str) -> str:
    """The liveliness key of a process: `wetbed/<run>/alive/<name>` (`*` matches every name)."""
    if name != "*":
        _check_chunk("process name", name)
    return f"{run_prefix(run)}/alive/{name}"


# -- codecs --------------------------------------------------------------------------------------

def encode(msg: dict) -> bytes:
    """A message as compact UTF-8 JSON."""
    return json.dumps(msg, separators=(",", ":")).encode()


def decode(payload: bytes | zenoh.ZBytes) -> dict:
    """A message from JSON bytes (or a Zenoh payload)."""
    return json.loads(payload.to_bytes() if isinstance(payload, zenoh.ZBytes) else payload)


# -- the bus -------------------------------------------------------------------------------------

_open_buses: weakref.WeakSet[Bus] = weakref.WeakSet()


def _close_forgotten() -> None:
    for bus in list(_open_buses):
        bus.close()


# A safety net only (close your Bus): zenoh-python runs Python callbacks on a non-daemon thread that
# lives as long as the session, and the interpreter joins such threads *before* atexit hooks run, so a
# forgotten session hangs exit forever. threading's own pre-join hook (private, as used by
# concurrent.futures) runs early enough.
getattr(threading, "_register_atexit", atexit.register)(_close_forgotten)


class Bus:
    """One process's Zenoh session for one run; closes the session on exit, also on exceptions."""

    def __init__(self, config: zenoh.Config, run: str):
        self.run = run
        self.prefix = run_prefix(run)
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: list[Any] = []
        mode = json.loads(config.get_json("mode"))
        # The configs list plain endpoints, not per-mode defaults.
        asked = json.loads(config.get_json("listen/endpoints"))
        self._asked: list[str] = asked if isinstance(asked, list) else []
        connect = json.loads(config.get_json("connect/endpoints"))
        self.connect: list[str] = connect if isinstance(connect, list) else []  # a client's router
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            where = self._asked if mode == "router" else self.connect
            verb = "listen on" if mode == "router" else "connect to"
            raise BusError(f"Zenoh {mode} session of run {run!r} could not {verb} {', '.join(where)}: "
                           f"{str(exc).split(' at /')[0].strip()}") from exc
        _open_buses.add(self)
        try:
            # What clients connect to: where the router really listens (its port, if it asked for 0).
            self.listen: list[str] = self._locators() if mode == "router" else []
        except BaseException:
            self.close()
            raise

    def _locators(self) -> list[str]:
        """The locators this router listens on, from its admin space."""
        zid = self.session.info.zid()
        for reply in self.session.get(f"@/{zid}/router", timeout=LOCATORS_TIMEOUT_S):
            if reply.ok is not None:
                return list(json.loads(reply.ok.payload.to_string())["locators"])
        raise BusError(f"the Zenoh router of run {self.run!r} did not tell its addresses within "
                       f"{LOCATORS_TIMEOUT_S:g} s")

    def local_endpoint(self) -> str:
        """Where a process on this host reaches this router: on 127.0.0.1 where the router listens there or
        on every address (`tcp/0.0.0.0:...`), else its first address."""
        for locator in self.listen:
            address = tcp_address(locator)
            if address is not None and address[0] == "127.0.0.1":
                return locator
        wildcard = any((a := tcp_address(e)) is not None and a[0] == "0.0.0.0" for e in self._asked)
        first = tcp_address(self.listen[0]) if self.listen else None
        if wildcard and first is not None:
            return endpoint(first[1])
        if not self.listen:
            raise BusError(f"the session of run {self.run!r} is not a router listening anywhere")
        return self.listen[0]

    @classmethod
    def router(cls, run: str, listen: list[str] | None = None) -> Bus:
        """The orchestrator's router session (see `router_config`); `listen` holds where it really listens."""
        return cls(router_config(listen), run)

    @classmethod
    def client(cls, run: str, connect: list[str] | str, timeout_s: float = CONNECT_TIMEOUT_S) -> Bus:
        """A client session connected to the orchestrator's router (trying for `timeout_s`)."""
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        return cls(client_config(endpoints, timeout_s), run)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """Whether the session has been closed."""
        return self.session.is_closed()

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent."""
        _open_buses.discard(self)
        with self._lock:
            entities, self._entities = self._entities, []
            publishers, self._publishers = list(self._publishers.values()), {}
        if self.session.is_closed():
            return
        for entity in [*entities, *publishers]:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass  # already gone with the session
        try:
            self.session.close()
        except zenoh.ZError as exc:  # never mask the exception that is unwinding through __exit__
            _log.warning("closing the Zenoh session of run %s: %s", self.run, exc)

    def has_router(self) -> bool:
        """Whether this session is connected to a router now (a client's link may be lost for a while)."""
        return bool(self.session.info.routers_zid())

    def _keep(self, entity: Any) -> Any:
        with self._lock:
            self._entities.append(entity)
        return entity

    def publish(self, topic: str, msg: dict) -> None:
        """Publish a JSON message on a log topic, through a publisher declared on first use."""
        pub = self._publishers.get(topic)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(topic)
                if pub is None:
                    pub = self._publishers[topic] = self.session.declare_publisher(key(self.run, topic))
        pub.put(encode(msg))

    def subscribe(self, topic: str, callback: Callable[[str, dict], None]) -> zenoh.Subscriber:
        """Call `callback(topic, msg)` for each message on a topic or pattern (`/robots/*/uwb`, `/**`)."""
        run = self.run

        def on_sample(sample: zenoh.Sample) -> None:
            callback(topic_of(run, sample.key_expr), decode(sample.payload))

        return self._keep(self.session.declare_subscriber(key(run, topic), on_sample))

    def mailbox(self, topic: str, capacity: int = MAILBOX_CAPACITY) -> Mailbox:
        """Messages on a topic or pattern queued inside Zenoh, for the caller's loop to drain.

        Unlike `subscribe`, no Python runs on Zenoh's threads, so a busy process never keeps them
        from sending the keep-alives its lease depends on. When the loop falls this far behind, the
        oldest messages are dropped (a ring), as an overloaded network would.
        """
        sub = self._keep(self.session.declare_subscriber(key(self.run, topic), zenoh.handlers.RingChannel(capacity)))
        return Mailbox(self.run, sub)

    def close_mailbox(self, box: Mailbox) -> None:
        """Stop a mailbox's subscription (a robot leaving a region of the floor, say)."""
        with self._lock:
            if box.subscriber in self._entities:
                self._entities.remove(box.subscriber)
        if not self.session.is_closed():
            box.subscriber.undeclare()

    def declare_alive(self, name: str) -> zenoh.LivelinessToken:
        """Declare this process alive as `name` until the token is undeclared or the session ends."""
        return self._keep(self.session.liveliness().declare_token(alive_key(self.run, name)))

    def watch_alive(self, callback: Callable[[str, bool], None]) -> zenoh.Subscriber:
        """Call `callback(name, alive)` for each token of the run that appears or disappears (and those present)."""
        prefix = f"{self.prefix}/alive/"

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr)[len(prefix):], sample.kind == zenoh.SampleKind.PUT)

        return self._keep(self.session.liveliness().declare_subscriber(
            alive_key(self.run, "*"), on_sample, history=True))

    def router_holds(self, token_key: str, timeout_s: float = 1.0) -> bool | None:
        """Whether this client's router has the liveliness token `token_key` now, as the router itself says;
        None if no router answers (the link is down, or the router too slow)."""
        for zid in self.session.info.routers_zid():
            # The router's admin space answers only over a working link (the orchestrator's router has one):
            # asked before and after, so that a link lost meanwhile is not taken for a missing token.
            def answers(router: zenoh.ZenohId = zid) -> bool:
                return any(r.ok is not None for r in self.session.get(f"@/{router}/router", timeout=timeout_s))

            if answers():
                held = any(r.ok is not None for r in self.session.liveliness().get(token_key, timeout=timeout_s))
                if held or answers():
                    return held
        return None

    def alive_names(self, timeout_s: float = 1.0) -> set[str]:
        """The names whose liveliness tokens exist now (a liveliness query)."""
        prefix = f"{self.prefix}/alive/"
        names = set()
        for reply in self.session.liveliness().get(alive_key(self.run, "*"), timeout=timeout_s):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr)[len(prefix):])
        return names

    def runs_alive(self, timeout_s: float = 1.0) -> dict[str, set[str]]:
        """Every run at this router and the names alive in it (a liveliness query over all runs)."""
        runs: dict[str, set[str]] = {}
        for reply in self.session.liveliness().get("wetbed/*/alive/*", timeout=timeout_s):
            if reply.ok is not None:
                _, run, _, name = str(reply.ok.key_expr).split("/", 3)
                runs.setdefault(run, set()).add(name)
        return runs

    def queryable(self, path: str, handler: Callable[[str, dict | None], dict | None]) -> zenoh.Queryable:
        """Answer queries on `ctl/<path>` (wildcards allowed) with `handler(path, request) -> reply or None`."""
        prefix = f"{self.prefix}/ctl/"

        def on_query(query: zenoh.Query) -> None:
            asked = str(query.key_expr)
            request = decode(query.payload) if query.payload else None
            try:
                reply = handler(asked[len(prefix):], request)
            except Exception as exc:  # noqa: BLE001 -- the asker must learn why, not wait for a timeout
                query.reply_err(encode({"error": f"{type(exc).__name__}: {exc}"}))
                return
            if reply is not None:
                query.reply(asked, encode(reply))

        return self._keep(self.session.declare_queryable(ctl_key(self.run, path), on_query))

    def get(self, path: str, timeout_s: float = 2.0, request: dict | None = None) -> dict | None:
        """Ask the queryable at `ctl/<path>`; its JSON reply, or None if nobody answered in time."""
        replies = self.session.get(ctl_key(self.run, path), timeout=timeout_s,
                                   payload=None if request is None else encode(request))
        for reply in replies:
            result = reply.result  # a Sample, or the ReplyError of a reply that is not ok
            if isinstance(result, zenoh.Sample):
                return decode(result.payload)
            try:
                error = decode(result.payload).get("error")
            except ValueError:
                # Not a handler's error but Zenoh's own (its payload is plain text, "Timeout"): the
                # queryable did not answer in time, which a loaded machine makes routine.
                _log.debug("%s: %s", ctl_key(self.run, path), result.payload.to_string())
                return None
            raise BusError(f"{ctl_key(self.run, path)}: {error}")
        return None


class Mailbox:
    """A subscriber's queue of messages, drained by the process's own loop (see `Bus.mailbox`)."""

    def __init__(self, run: str, subscriber: zenoh.Subscriber):
        self.run = run
        self.subscriber = subscriber

    def drain(self, limit: int = 100_000) -> list[tuple[str, dict]]:
        """Every message waiting, oldest first, as (topic, message)."""
        out: list[tuple[str, dict]] = []
        while len(out) < limit:
            sample = self.subscriber.try_recv()
            if sample is None:
                break
            topic = topic_of(self.run, sample.key_expr)
            try:
                out.append((topic, decode(sample.payload)))
            except ValueError as exc:  # not JSON: dropped as a robot drops a corrupt packet
                wire.drop(topic, sample.payload.to_bytes()[:200], exc)
        return out


class AliveSet:
    """The run's live process names, kept current by a liveliness subscriber; thread-safe."""

    def __init__(self, bus: Bus):
        self._cond = threading.Condition()
        self.alive: set[str] = set()
        self.lost: list[str] = []  # names that appeared and then disappeared, in order
        self.returned: list[tuple[str, float]] = []  # (name, seconds away) of each return after a loss
        self._gone: dict[str, float] = {}  # name -> when (monotonic) it disappeared, while it stays away
        self.subscriber = bus.watch_alive(self._on_change)

    def _on_change(self, name: str, alive: bool) -> None:
        with self._cond:
            if alive:
                self.alive.add(name)
                went = self._gone.pop(name, None)
                if went is not None:
                    self.returned.append((name, time.monotonic() - went))
            elif name in self.alive:
                self.alive.discard(name)
                self.lost.append(name)
                self._gone[name] = time.monotonic()
            self._cond.notify_all()

    def gone(self) -> dict[str, float]:
        """The names that appeared and are away now, each with the monotonic time it went."""
        with self._cond:
            return dict(self._gone)

    def wait_returned(self, name: str, timeout_s: float) -> bool:
        """Wait until `name` has come back after going away; whether it has."""
        with self._cond:
            return self._cond.wait_for(lambda: any(n == name for n, _ in self.returned), timeout_s)

    def wait_for(self, names: Iterable[str], timeout_s: float) -> set[str]:
        """Wait until every name is alive; the names still missing at the timeout (empty if none)."""
        wanted = set(names)
        with self._cond:
            self._cond.wait_for(lambda: wanted <= self.alive, timeout_s)
            return wanted - self.alive

    def wait_lost(self, timeout_s: float, names: Iterable[str] | None = None) -> list[str]:
        """Wait until some name (or every one of `names`) has disappeared; the names lost so far."""
        wanted = None if names is None else set(names)
        with self._cond:
            self._cond.wait_for(lambda: wanted <= set(self.lost) if wanted else bool(self.lost), timeout_s)
            return list(self.lost)


class MailboxLike(Protocol):
    """What a loop uses of a Mailbox."""

    def drain(self, limit: int = ...) -> list[tuple[str, dict]]:
        """Every message waiting, oldest first, as (topic, message)."""
        ...


class BusLike(Protocol):
    """What distributed mode's loops use of a Bus, so that they also run against an in-memory one."""

    def publish(self, topic: str, msg: dict) -> None:
        """Publish a JSON message on a log topic."""
        ...

    def subscribe(self, topic: str, callback: Callable[[str, dict], None]) -> object:
        """Call `callback(topic, msg)` for each message on a topic or pattern."""
        ...

    def mailbox(self, topic: str) -> MailboxLike:
        """Messages on a topic or pattern, queued for the caller's loop to drain."""
        ...

    def close_mailbox(self, box: Any) -> None:
        """Stop a mailbox's subscription."""
        ...

    def declare_alive(self, name: str) -> object:
        """Declare this process alive as `name`."""
        ...

    def get(self, path: str, timeout_s: float = 2.0, request: dict | None = None) -> dict | None:
        """Ask the queryable at `ctl/<path>`; its reply, or None if nobody answered in time."""
        ...

    def queryable(self, path: str, handler: Callable[[str, dict | None], dict | None]) -> object:
        """Answer queries at `ctl/<path>` with `handler(path, request)`."""
        ...
