"""The live view: a running round served over Foxglove's WebSocket protocol by the Foxglove SDK, from the
process that owns the physics, with the log's topics and JSON schemas (every message the log gets)."""

from __future__ import annotations

import socket
import sys
import threading
import time
from typing import Any

from planner.errors import BadInputError

DEFAULT = "127.0.0.1:8765"
# Topics drawn once (the floor, the plan): kept and sent again to a client that subscribes later.
LATCHED = ("/scene", "/plan")
# ... and sent again every this many wall seconds: the SDK may call on_subscribe before the new
# subscription receives messages, so a resend from there alone can miss it (1 in 5 tests under load).
RESEND_S = 1.0


def parse_address(text: str) -> tuple[str, int]:
    """`HOST:PORT` (IPv6 in brackets) as (host, port), or a BadInputError naming --live."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise BadInputError(f"--live {text!r}: expected HOST:PORT, as {DEFAULT}")
    return host, int(port)


def check_free(text: str) -> None:
    """A BadInputError, before anything starts, where the address cannot be served (taken, not this host's)."""
    host, port = parse_address(text)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as err:
            hint = "the port is taken (another live view?): give another" if err.errno == 98 else \
                "this host cannot serve that address"
            raise BadInputError(f"--live {text}: {hint} ({err.strerror}); e.g. --live {host}:{port + 1}") from None


def open_live(address: str | None, name: str) -> LiveView | None:
    """A live view at `address` (None: none), announced on stderr."""
    if address is None:
        return None
    view = LiveView(address, name)
    view.announce()
    return view


class LiveView:
    """A Foxglove WebSocket server of its own (own SDK context); `message` sends one logged message."""

    def __init__(self, address: str, name: str) -> None:
        import foxglove

        host, port = parse_address(address)
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, tuple[int, bytes]] = {}
        self._lock = threading.Lock()
        self._resent = time.monotonic()
        self._server = foxglove.start_server(name=f"wetbed {name}", host=host, port=port, context=self._context,
                                             server_listener=_resender(self))
        self.host, self.port = host, self._server.port

    @property
    def url(self) -> str:
        """The WebSocket URL a client opens."""
        return f"ws://{self.host}:{self.port}"

    def announce(self) -> None:
        """Say where to look, on stderr."""
        print(f"live view: {self.url} (Foxglove: Open connection, Foxglove WebSocket, this URL)",
              file=sys.stderr, flush=True)

    def message(self, t_ns: int, topic: str, schema_name: str, data: bytes) -> None:
        """Send a message as the log holds it: its topic, its schema's name and JSON schema, its bytes."""
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channels[topic] = self._channel(topic, schema_name)
            if topic in LATCHED:
                self._latched[topic] = (t_ns, data)
            now = time.monotonic()
            again = now - self._resent >= RESEND_S
            if again:
                self._resent = now
        channel.log(data, log_time=t_ns)
        if again:
            for latched in LATCHED:
                self.resend(latched)

    def resend(self, topic: str) -> None:
        """A latched topic's last message again (a client just subscribed to it, or RESEND_S passed)."""
        with self._lock:
            last, channel = self._latched.get(topic), self._channels.get(topic)
        if last is not None and channel is not None:
            channel.log(last[1], log_time=last[0])

    def _channel(self, topic: str, schema_name: str) -> Any:
        from testbed.log.recorder import schema_bytes

        schema = self._foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema_bytes(schema_name))
        return self._foxglove.Channel(topic, schema=schema, message_encoding="json", context=self._context)

    def close(self) -> None:
        """Stop the server (its clients see it close)."""
        self._server.stop()


def _resender(view: LiveView) -> Any:
    """The server's listener: a new subscription to a latched topic gets its last message."""
    import foxglove

    class Resend(foxglove.ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if channel.topic in LATCHED:
                view.resend(channel.topic)

    return Resend()
