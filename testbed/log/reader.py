"""The one place that reads a log: a whole MCAP file, or what a killed writer left of one."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import struct
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any, BinaryIO, TypeVar

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from planner.errors import BadInputError
from testbed.log.messages import TypedMessage

M = TypeVar("M", bound=TypedMessage)

_ROBOT_TOPIC = re.compile(r"^/(?:truth|robots)/([^/]+)/")
# What mcap's StreamReader raises on a record cut off by the end of the file (or on bytes that are no MCAP).
_BAD_RECORD = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError)


class LogError(BadInputError):
    """A file that is not a readable MCAP log; the message names the file."""


@dataclass(frozen=True)
class Log:
    """A decoded log: metadata, messages by topic in log-time order, and whether the file was cut short."""

    path: Path
    metadata: dict[str, dict[str, str]]  # metadata record name -> its string map, as in the file
    messages: dict[str, list[tuple[float, dict]]]  # topic -> [(log time s, decoded message)], time order
    schemas: dict[str, str]  # topic -> schema name
    truncated: bool  # no footer: the writer died before close(); every complete chunk is still here
    last_time_s: float | None  # latest log time of any message, None for a log without messages

    def topic(self, name: str) -> list[tuple[float, dict]]:
        """The (log time s, message) pairs of topic `name`; empty if the log has none."""
        return self.messages.get(name, [])

    def typed(self, name: str, cls: type[M]) -> list[tuple[float, M]]:
        """The (log time s, message) pairs of topic `name` read as `cls` (testbed.log.messages); empty if
        the log has none. A topic logged under another schema than `cls.SCHEMA` is a LogError."""
        entries = self.messages.get(name)
        if not entries:
            return []
        logged = self.schemas.get(name)
        if logged != cls.SCHEMA:
            raise LogError(f"{self.path}: {name} holds {logged} messages, not {cls.SCHEMA}")
        try:
            return [(t, cls.from_json(msg)) for t, msg in entries]
        except (KeyError, TypeError, ValueError) as err:
            raise LogError(f"{self.path}: a message on {name} is not a valid {cls.SCHEMA} ({err!r})") from None

    def topics(self) -> list[str]:
        """Every topic with at least one message, in order of first appearance."""
        return list(self.messages)

    def robot_ids(self) -> list[str]:
        """Robot ids found in /truth/<id>/... and /robots/<id>/... topics, in natural order (nc2 < nc10)."""
        ids = {m.group(1) for t in self.messages if (m := _ROBOT_TOPIC.match(t))}
        return sorted(ids, key=_natural_key)

    def poses(self, robot_id: str) -> np.ndarray:
        """The true poses of a robot as a (T, 4) array of [t_s, x_m, y_m, yaw_rad]."""
        rows = []
        for t, msg in self.topic(f"/truth/{robot_id}/pose"):
            pose = msg["pose"]
            p, q = pose["position"], pose["orientation"]
            yaw = math.atan2(2.0 * (q["w"] * q["z"] + q["x"] * q["y"]), 1.0 - 2.0 * (q["y"] ** 2 + q["z"] ** 2))
            rows.append((t, p["x"], p["y"], yaw))
        return np.array(rows, dtype=float).reshape(-1, 4)

    @property
    def scenario_text(self) -> str | None:
        """The scenario file's text from the `scenario` metadata record."""
        return self.metadata.get("scenario", {}).get("text")

    @property
    def run(self) -> dict[str, Any]:
        """The `run` metadata record with JSON-encoded values (numbers, lists, objects) decoded."""
        return {k: _maybe_json(v) for k, v in self.metadata.get("run", {}).items()}


def _natural_key(s: str) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", s)]


def _maybe_json(value: str) -> Any:
    try:
        return json.loads(value)
    except ValueError:
        return value


def read_log(path: str | PathLike[str]) -> Log:
    """Read an MCAP log linearly; a file whose writer was killed gives every complete chunk, truncated=True."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            metadata, schema_names, channels, raw, truncated = _scan(path, f)
    except OSError as err:
        raise LogError(f"{path}: cannot read log: {err.strerror}") from None

    messages: dict[str, list[tuple[float, dict]]] = {}
    last_ns: int | None = None
    for topic, entries in raw.items():
        if any(b[0] < a[0] for a, b in itertools.pairwise(entries)):
            entries.sort(key=lambda e: e[0])
        try:
            messages[topic] = [(t / 1e9, json.loads(data)) for t, data in entries]
        except ValueError as err:
            raise LogError(f"{path}: message on {topic} is not JSON ({err})") from None
        if entries and (last_ns is None or entries[-1][0] > last_ns):
            last_ns = entries[-1][0]
    schemas = {}
    for channel in channels.values():
        if channel.topic in messages:
            schemas[channel.topic] = schema_names.get(channel.schema_id, "")
    return Log(
        path=path,
        metadata=metadata,
        messages=messages,
        schemas=schemas,
        truncated=truncated,
        last_time_s=None if last_ns is None else last_ns / 1e9,
    )


def _scan(path: Path, f: BinaryIO) -> tuple[dict, dict[int, str], dict[int, Channel], dict, bool]:
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise LogError(f"{path}: empty file, not an MCAP log")
    # A linear read needs neither the summary nor the footer, which a killed writer never wrote.
    records = StreamReader(f, validate_crcs=True).records
    try:
        first = next(records)
    except _BAD_RECORD as err:
        raise LogError(f"{path}: not an MCAP file ({err})") from None
    if not isinstance(first, Header):
        raise LogError(f"{path}: not an MCAP file (no header record)")

    schema_names: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    raw: dict[str, list[tuple[int, bytes]]] = {}
    try:
        for record in records:
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise LogError(f"{path}: message on unknown channel {record.channel_id}")
                raw.setdefault(channel.topic, []).append((record.log_time, record.data))
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Schema):
                schema_names[record.id] = record.name
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
    except _BAD_RECORD as err:
        # A killed writer leaves a valid prefix: only the last, partial record fails, at the end of the
        # file. A failure before the end means damage in the middle, which is an error, not a crash.
        if f.tell() < size:
            raise LogError(f"{path}: damaged MCAP record before byte {f.tell()} of {size} ({err!r})") from None
        return metadata, schema_names, channels, raw, True
    return metadata, schema_names, channels, raw, False
