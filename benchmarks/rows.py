"""A benchmark's rounds in a JSON file: read back to resume, written again after every round."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = ("a JSON file of rounds: those already in it are not run again, new ones are added as they "
        "finish, and the table covers all of them (to resume, or to run parts at different times)")


def add_rows_option(parser: argparse.ArgumentParser) -> None:
    """The --rows FILE option every resumable benchmark takes."""
    parser.add_argument("--rows", type=Path, default=None, metavar="FILE", help=HELP)


def load_rows(path: Path | None) -> list[dict]:
    """The rounds already in `path` (none without a file)."""
    return json.loads(path.read_text()) if path is not None and path.exists() else []


def save_rows(path: Path | None, rows: list[dict]) -> None:
    """Write every round so far to `path`, if given (through a temporary file: a kill loses nothing)."""
    if path is None:
        return
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(rows, indent=1))
    tmp.replace(path)
