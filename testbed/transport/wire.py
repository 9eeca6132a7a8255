"""Reading messages off the wire: one that does not parse is dropped, counted and said, never fatal.

Every message on the bus comes from this code, so a malformed one means the transport delivered
something it should not have (seen once: a robot's proximity mailbox handed a message without its
envelope after the router had been stopped past its lease). A real robot drops a bad packet and
carries on; so does every process here, saying on stderr what it dropped, the first few times.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")

SHOWN = 3  # malformed messages said on stderr per process; the rest only counted

dropped: Counter[str] = Counter()  # this process's malformed messages, by topic


def parsed(messages: Iterable[tuple[str, Any]], read: Callable[[Mapping[str, Any]], T]) -> list[tuple[str, T]]:
    """The messages that `read` parses, as (topic, value), in order; any other dropped and counted."""
    out: list[tuple[str, T]] = []
    for topic, data in messages:
        try:
            out.append((topic, read(data)))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            drop(topic, data, exc)
    return out


def drop(topic: str, data: Any, exc: Exception) -> None:
    """Count a malformed message on `topic`, and say it on stderr if it is among the first few."""
    dropped[topic] += 1
    if sum(dropped.values()) <= SHOWN:
        text = json.dumps(data, default=str)
        shown = text if len(text) <= 200 else text[:200] + "..."
        print(f"wetbed: dropped a malformed message on {topic} ({type(exc).__name__}: {exc}): {shown}",
              file=sys.stderr, flush=True)
