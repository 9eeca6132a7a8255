"""Fuzzing the scenario loader: whatever a file holds, the answer is a Scenario or one ScenarioError line.

The cases are generated from scenarios/paper20.toml with a fixed seed, so every run tries the same
ones: truncations, byte flips, deletions and insertions, bytes that are not UTF-8, every key given
a value of each wrong type, out-of-range numbers, nan, inf and numbers too long for TOML, empty
tables, duplicate and unknown keys, keys in the wrong table and nesting too deep, and keys fine
one by one but impossible together. A case built to be broken must be refused; a random mutation
may also still load. Anything but a ScenarioError (a warning too) is a bug of the loader.
Most cases call `load` in this process; a few run `wetbed plan` as a user would.
"""

from __future__ import annotations

import json
import random
import re
import subprocess
import sys
import tomllib
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pytest
from conftest import ROOT

from testbed.config import scenario as sc
from testbed.config.scenario import ScenarioError, load, scenario_keys, to_toml

SEED = 14
PAPER20 = (ROOT / "scenarios" / "paper20.toml").read_bytes()
TEXT = PAPER20.decode()
BASE = tomllib.loads(TEXT)
KEYS = [k.key for k in scenario_keys()]
TABLES = ["area", "wet_robot", "transmitter", "channel", "harvesters", "harvesters.model", "noncooperative",
          "planner", "testbed", "uwb", "clocks", "network", "world", "world.channel", "uav"]
REQUIRED_TABLES = {"area", "wet_robot", "harvesters"}


class Case(NamedTuple):
    """One generated file: what it is (for the failure message), its bytes, and whether it must be refused."""

    name: str
    data: bytes
    broken: bool


# --- writing edited scenarios, with TOML literals no dict can hold (dates, nan, long integers) ----


def _with(changes: dict[str, Any], raw: dict[str, str] | None = None) -> bytes:
    """paper20 with dotted keys set; a value "@RAWn@" is written as the literal raw["@RAWn@"]."""
    data = json.loads(json.dumps(BASE))
    for dotted, value in changes.items():
        *tables, key = dotted.split(".")
        table = data
        for t in tables:
            table = table.setdefault(t, {})
        table[key] = value
    text = to_toml(data)
    for mark, literal in (raw or {}).items():
        text = text.replace(json.dumps(mark), literal)
    return text.encode()


# An [[obstacles]] table of each kind clear of paper20's harvesters and start, key by key.
OBSTACLE_BASE = {"box": {"kind": '"box"', "center": "[4.0, 1.0]", "size_m": "[1.0, 0.4]", "yaw_deg": "10.0"},
                 "cylinder": {"kind": '"cylinder"', "center": "[4.0, 1.0]", "radius_m": "0.3"},
                 "polygon": {"kind": '"polygon"', "points": "[[3.5, 0.8], [4.5, 0.8], [4.0, 1.4]]"}}


def _obstacle(key: str, literal: str) -> bytes:
    """paper20 with one obstacle of the kind that has `key`, that key written as the literal."""
    kind = next((k for k, keys in OBSTACLE_BASE.items() if key in keys and key != "kind"), "box")
    table = {**OBSTACLE_BASE[kind], "height_m": "1.0", key: literal}
    return (TEXT + "\n[[obstacles]]\n" + "".join(f"{k} = {v}\n" for k, v in table.items())).encode()


def _raw(key: str, literal: str) -> bytes:
    if key.startswith("obstacles[]."):
        return _obstacle(key.removeprefix("obstacles[]."), literal)
    return _with({key: "@RAW0@"}, {"@RAW0@": literal})


def _hint(key: str) -> Any:
    return sc._optional(sc._leaf_types()[key][0])[0]


def _shaped(key: str, literal: str) -> str:
    """A literal where the key wants a number: in each place of a point, or as the one item of a list."""
    hint = _hint(key)
    if sc._is_list(hint):
        item = sc.get_args(hint)[0]
        return f"[[{literal}, {literal}]]" if sc.get_origin(item) is tuple else f"[{literal}]"
    if sc.get_origin(hint) is tuple:
        return f"[{literal}, {literal}]"
    return literal


# --- the generators -----------------------------------------------------------------------------


def truncations(rng: random.Random, n: int) -> Iterator[Case]:
    """Cut anywhere before the harvesters' list is closed (broken), or anywhere after (may load)."""
    end = TEXT.index("]\n", TEXT.index("positions = [")) + 1
    for _ in range(n):
        cut = rng.randrange(0, end)
        yield Case(f"truncated at {cut}", PAPER20[:cut], True)
    for _ in range(n // 4):
        cut = rng.randrange(end, len(PAPER20))
        yield Case(f"truncated at {cut}", PAPER20[:cut], False)


def byte_mutations(rng: random.Random, n: int) -> Iterator[Case]:
    """Random bit flips, deletions, insertions and replacements by TOML's own punctuation: may load."""
    punctuation = b'[]{}=,.#"\'\n -+eE_0123456789abtrufnl\\'
    for i in range(n):
        data = bytearray(PAPER20)
        for _ in range(rng.choice((1, 1, 2, 3, 8))):
            at = rng.randrange(len(data))
            kind = i % 4
            if kind == 0:
                data[at] ^= 1 << rng.randrange(8)
            elif kind == 1:
                del data[at: at + rng.randrange(1, 6)]
            elif kind == 2:
                data[at:at] = bytes([rng.randrange(256)])
            else:
                data[at] = rng.choice(punctuation)
        yield Case(f"mutation {i}", bytes(data), False)


LITERALS = ["-1", "0", "-0.0", "1e400", "-1e400", "nan", "-inf", "inf", "true", '"x"', '""', "[]", "{}",
            "[1]", "[1, 2, 3]", '["a", "b"]', "{ a = 1 }", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z",
            "0x10", "0o17", "0b101", "1_000", "9223372036854775808", "-9223372036854775809", "1e308",
            "5e-324", "0.5", "2", "240", "100000", "[[0.5, 0.5]]", "[[1, 2], [1, 2]]"]


def token_swaps(rng: random.Random, n: int) -> Iterator[Case]:
    """A value of paper20 replaced by another TOML literal: may load."""
    values = [m for m in re.finditer(r"(?m)(?<== )[^\n#]+$|-?\d[\d.e+_-]*", TEXT)
              if "#" not in TEXT[TEXT.rfind("\n", 0, m.start()) + 1: m.start()]]
    for _ in range(n):
        m = rng.choice(values)
        literal = rng.choice(LITERALS)
        yield Case(f"value {m.group()!r} at {m.start()} as {literal}",
                   (TEXT[: m.start()] + literal + TEXT[m.end():]).encode(), False)


def not_utf8(rng: random.Random, n: int) -> Iterator[Case]:
    """Bytes that are not UTF-8 anywhere in the file, comments included: broken."""
    bad = [b"\xff", b"\xfe\xff", b"\xc3\x28", b"\x80", b"\xed\xa0\x80", b"\xe2\x82", b"\xf8\x88\x80\x80\x80",
           b"\xc0\xaf", b"caf\xe9"]
    for i in range(n):
        at = rng.randrange(len(PAPER20) + 1)
        yield Case(f"not UTF-8 {i} at {at}", PAPER20[:at] + rng.choice(bad) + PAPER20[at:], True)


def wrong_types() -> Iterator[Case]:
    """Every key given each value of a type it cannot be: broken."""
    everywhere = ["true", "{ a = 1 }", "1979-05-27T07:32:00"]
    for key in KEYS:
        hint = _hint(key)
        own = ["7", '["a"]', '""'] if hint is str else ['"x"', "[]"]
        if hint in (int, float):
            own += ["[1, 2]"] + (["1.5"] if hint is int else [])
        elif not sc._is_list(hint):  # a point
            own += ["1", "[1]", "[1, 2, 3]", '["a", "b"]']
        elif sc.get_origin(sc.get_args(hint)[0]) is tuple:  # a list of points
            own += ["1", "[1, 2]", "[[1, 2, 3]]", '[["a", "b"]]']
        else:  # a list of numbers
            own += ["1", '["a"]', "[[1, 2]]", "[1, true]"]
        for literal in everywhere + own:
            yield Case(f"{key} = {literal}", _raw(key, literal), True)


def _outside(rules: sc.KeySpec, integer: bool) -> list[float]:
    """Numbers just outside a key's bounds."""
    step = 1 if integer else 1e-9
    out: list[float] = []
    if rules.gt is not None:
        out += [rules.gt, rules.gt - 1]
    if rules.ge is not None:
        out += [rules.ge - step, rules.ge - 1000]
    if rules.le is not None:
        out += [rules.le + step, rules.le * 10 + 1]
    if rules.lt is not None:
        out += [rules.lt, rules.lt + step]
    return out


def out_of_range() -> Iterator[Case]:
    """Every bounded number just outside its bounds: broken."""
    for key in KEYS:
        hint, rules = sc._leaf_types()[key]
        integer = _hint(key) is int
        for x in _outside(rules, integer):
            literal = str(int(x)) if integer else repr(float(x))
            yield Case(f"{key} = {literal} (out of range)", _raw(key, _shaped(key, literal)), True)


def non_finite() -> Iterator[Case]:
    """nan, inf and integers too long for TOML in every numeric key (broken); huge finite ones (may load)."""
    for key in KEYS:
        if _hint(key) is str:
            continue
        for literal in ("nan", "-9e999", "9223372036854775808", "1" + "0" * 400, "9" * 5000):
            yield Case(f"{key} = {literal[:24]}", _raw(key, _shaped(key, literal)), True)
        for literal in ("1.7976931348623157e308", "9223372036854775807", "5e-324"):
            yield Case(f"{key} = {literal} (huge or tiny)", _raw(key, _shaped(key, literal)), False)
    huge = [[1.7e308, 1.7e308], [1.6e308, 1.7e308], [1.0, 1.0], [1.7e308, 1.7e308]]
    yield Case("floor and harvesters of 1e308 m", _with({"area.size_m": [1.79e308, 1.79e308],
                                                         "harvesters.positions": huge}), True)


def _table_span(name: str) -> tuple[int, int] | None:
    """Where the table `name`'s body is in paper20, its header excluded."""
    header = f"[{name}]\n"
    if header not in TEXT:
        return None
    start = TEXT.index(header) + len(header)
    nxt = TEXT.find("\n[", start)
    return start, len(TEXT) if nxt < 0 else nxt + 1


def empty_tables() -> Iterator[Case]:
    """A table with nothing in it (broken when required, else may load), an empty or comment-only file."""
    for name in TABLES:
        span = _table_span(name)
        text = TEXT[: span[0]] + TEXT[span[1]:] if span else TEXT + f"\n[{name}]\n"
        yield Case(f"[{name}] empty", text.encode(), name in REQUIRED_TABLES)
    for text in ("", "\n", "   \n\t\n", "# only a comment\n", "[area]\n", "\ufeffname = 'x'\n"):
        yield Case(f"file {text!r}", text.encode(), True)


KEY_LINE = re.compile(r"(?m)^(\w+) = [^\n]*\n")


def duplicates(rng: random.Random, n: int) -> Iterator[Case]:
    """A key line or a table header given twice: broken (TOML forbids both)."""
    lines = list(KEY_LINE.finditer(TEXT))
    headers = list(re.finditer(r"(?m)^\[\w+\]\n", TEXT))
    for _ in range(n):
        m = rng.choice(lines)
        again = m.group(1) + " = " + rng.choice(["1", '"x"', "[1, 2]", m.group()[len(m.group(1)) + 3:-1]])
        yield Case(f"{m.group(1)} twice", (TEXT[: m.end()] + again + "\n" + TEXT[m.end():]).encode(), True)
    for m in headers:
        yield Case(f"{m.group()[:-1]} twice", (TEXT + "\n" + m.group() + "x_y = 1\n").encode(), True)


def unknown_keys(rng: random.Random, n: int) -> Iterator[Case]:
    """A key no table knows, or a known one with a typo, at the top or in any table: broken."""
    names = set(KEYS) | {k.rsplit(".", 1)[-1] for k in KEYS} | {t.split(".")[0] for t in TABLES}
    for i in range(n):
        key = rng.choice(KEYS).rsplit(".", 1)[-1]
        cut = rng.randrange(len(key))
        typo = key[:cut] + key[cut + 1:] if i % 2 else key + rng.choice(["s", "_x", "2"])
        if typo in names or not typo:
            typo = f"zz_{typo}"
        table = rng.choice(["", *TABLES])
        line = f'{typo} = {rng.choice(["1", "0.5", chr(34) + "x" + chr(34), "[1, 2]", "{ a = 1 }"])}\n'
        if not table:
            text = line + TEXT
        else:
            span = _table_span(table)
            text = TEXT[: span[0]] + line + TEXT[span[0]:] if span else TEXT + f"\n[{table}]\n{line}"
        yield Case(f"unknown {table or '(top)'}.{typo}", text.encode(), True)
    yield Case('quoted key with a line separator', (TEXT + '\n[uav]\n"a\u2028b" = 1\n').encode(), True)


def wrong_nesting(rng: random.Random, n: int) -> Iterator[Case]:
    """Tables where keys belong, keys in another table, arrays of tables, nesting too deep: broken."""
    fixed = {
        "[area.size_m]": TEXT.replace("[area]\nsize_m = [10.0, 10.0]\n", "[area.size_m]\nx = 10.0\n"),
        "[[harvesters]]": TEXT.replace("[harvesters]", "[[harvesters]]"),
        "[uwb.testbed]": TEXT + "\n[uwb.testbed]\nphysics_hz = 240\n",
        "name as a table": TEXT.replace('name = "paper20"', 'name = { first = "paper" }'),
        "seed as a table": TEXT.replace("seed = 1\n", "[seed]\nvalue = 1\n"),
        "area as a value": TEXT.replace("[area]\nsize_m = [10.0, 10.0]\n", "").replace("seed = 1", "seed = 1\narea = [10, 10]"),
        "wet_robot under harvesters": TEXT.replace("[wet_robot]", "[harvesters.wet_robot]"),
        "world.channel a list": TEXT + "\n[world]\nchannel = [1.73]\n",
        "[[world.channel]]": TEXT + "\n[[world.channel]]\nexponent = 2.0\n",
        "dotted key into a closed table": TEXT + "\ntestbed.physics_hz = 100\n",
        "world.harvester_model.model": TEXT + "\n[world.harvester_model.model]\ntau = 2\n",
    }
    for name, text in fixed.items():
        yield Case(name, text.encode(), True)
    for depth in (3, 50, 400, 2000, 100000):
        yield Case(f"array nested {depth} deep", TEXT.replace('"paper20"', "[" * depth + "]" * depth).encode(), True)
        inline = "{ a = " * depth + "1" + " }" * depth
        yield Case(f"inline table nested {depth} deep", (TEXT + f"\n[uav]\nx = {inline}\n").encode(), True)
    spans = {t: _table_span(t) for t in TABLES if _table_span(t)}
    for i in range(n):  # a key line moved into a table that does not have such a key
        source, target = rng.sample(sorted(spans), 2)
        lines = list(KEY_LINE.finditer(TEXT, *spans[source]))
        if not lines:
            continue
        m = rng.choice(lines)
        if f"{target}.{m.group(1)}" in KEYS:
            continue
        text = TEXT[: m.start()] + TEXT[m.end():]
        at = text.index(f"[{target}]\n") + len(target) + 3
        yield Case(f"{source}.{m.group(1)} moved to [{target}] ({i})", (text[:at] + m.group() + text[at:]).encode(),
                   True)


def conflicts(rng: random.Random, n: int) -> Iterator[Case]:
    """Keys fine one by one, impossible together: broken."""
    positions = [list(p) for p in BASE["harvesters"]["positions"]]
    for i in range(n):
        kind = i % 8
        if kind == 0:  # a harvester on or overlapping another
            p = rng.choice(positions)
            q = [p[0] + rng.uniform(-0.07, 0.07), p[1] + rng.uniform(-0.07, 0.07)]
            yield Case(f"harvester on {p}", _with({"harvesters.positions": positions + [q]}), True)
        elif kind == 1:  # a harvester under the WET robot
            q = [0.5 + rng.uniform(-0.16, 0.16), 0.5 + rng.uniform(-0.16, 0.16)]
            yield Case(f"harvester at {q} under the start", _with({"harvesters.positions": positions + [q]}), True)
        elif kind == 2:  # a body in a wall
            q = [rng.choice([rng.uniform(0, 0.049), rng.uniform(9.951, 10)]), rng.uniform(1, 9)]
            yield Case(f"harvester at {q} in a wall", _with({"harvesters.positions": positions + [q]}), True)
        elif kind == 3:
            start = [rng.uniform(0, 0.179), rng.uniform(0.5, 9.5)][:: rng.choice((1, -1))]
            yield Case(f"start at {start} in a wall", _with({"wet_robot.start": start}), True)
        elif kind == 4:  # control ticks that are no whole number of physics steps
            physics = rng.randrange(1, 400)
            control = rng.choice([c for c in range(1, 2 * physics + 2) if physics % c])
            yield Case(f"control {control} Hz, physics {physics} Hz",
                       _with({"testbed": {"physics_hz": physics, "control_hz": control}}), True)
        elif kind == 5:
            yield Case("UWB faster than the physics", _with({"testbed": {"physics_hz": 60, "control_hz": 10},
                                                              "uwb": {"rate_hz": rng.uniform(60.001, 1e6)}}), True)
        elif kind == 6 and i % 24 == 6:  # more robots than the floor holds (43 with seed 1)
            count = rng.randrange(44, 1000)
            yield Case(f"{count} robots on 10 m x 10 m", _with({"noncooperative.count": count}), True)
        elif kind == 6:
            count = rng.randrange(6, 1000)
            yield Case(f"{count} robots on 4 m x 4 m", _with({"area.size_m": [4, 4], "noncooperative.count": count,
                                                              "harvesters.positions": [[2, 2]]}), True)
        else:
            key = rng.choice(["network.drop_probability", "uwb.dropout_probability", "uwb.outlier_probability"])
            yield Case(f"{key} = 1", _with({key: rng.choice([1, 1.0])}), True)


def obstacle_conflicts() -> Iterator[Case]:
    """Obstacles fine key by key, impossible on paper20's floor: broken."""
    def text(table: str) -> bytes:
        return (TEXT + "\n[[obstacles]]\n" + table).encode()
    yield Case("obstacle on the start", text('kind = "cylinder"\ncenter = [0.6, 0.6]\nradius_m = 0.2\n'), True)
    yield Case("obstacle over a harvester", text('kind = "box"\ncenter = [2.3, 2.0]\nsize_m = [0.6, 0.6]\n'), True)
    yield Case("obstacle through a wall", text('kind = "box"\ncenter = [9.9, 5.0]\nsize_m = [1.0, 0.4]\n'), True)
    yield Case("obstacle concave", text('kind = "polygon"\npoints = [[4, 1], [5, 1], [4.5, 1.2], [4.5, 2]]\n'), True)
    yield Case("obstacle box with a radius", text('kind = "box"\ncenter = [4, 1]\nsize_m = [1, 1]\nradius_m = 1\n'),
               True)
    yield Case("obstacle cylinder without a radius", text('kind = "cylinder"\ncenter = [4, 1]\n'), True)
    yield Case("obstacles as a table", (TEXT + '\n[obstacles]\nkind = "box"\n').encode(), True)
    yield Case("obstacles as a value", ('obstacles = [1, 2]\n' + TEXT).encode(), True)
    yield Case("obstacle robots cannot fit", text('kind = "box"\ncenter = [5.0, 5.0]\nsize_m = [9.9, 9.9]\n'), True)


def all_cases() -> list[Case]:
    """Every case, the same list on every run."""
    rng = random.Random(SEED)
    return [*truncations(rng, 100), *byte_mutations(rng, 150), *token_swaps(rng, 150), *not_utf8(rng, 25),
            *wrong_types(), *out_of_range(), *non_finite(), *empty_tables(), *duplicates(rng, 30),
            *unknown_keys(rng, 40), *wrong_nesting(rng, 40), *conflicts(rng, 96), *obstacle_conflicts()]


CASES = all_cases()


# --- the checks ---------------------------------------------------------------------------------


def refusal(path: Path, case: Case) -> str | None:
    """The one-line message `load` refuses the case with, None if it loads; raises on anything else."""
    path.write_bytes(case.data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            load(path)
        except ScenarioError as err:
            message = str(err)
            assert message.strip() and len(message.splitlines()) == 1 and len(message) < 600, message
            assert message.startswith(f"{path}: ") and type(err) is ScenarioError, message
            return message
    return None


def test_every_generated_file_is_a_scenario_or_one_scenario_error_line(tmp_path: Path) -> None:
    path = tmp_path / "fuzzed.toml"
    bugs, accepted = [], []
    for case in CASES:
        try:
            message = refusal(path, case)
        except Exception as err:  # every other exception is a finding: all of them are reported at once
            bugs.append(f"{case.name}: {type(err).__name__}: {err}"[:300])
            continue
        if message is None and case.broken:
            accepted.append(case.name)
    assert not bugs, f"{len(bugs)} of {len(CASES)} cases raised something else:\n" + "\n".join(bugs[:30])
    assert not accepted, f"broken cases loaded: {accepted[:30]}"
    assert len(CASES) > 1200 and sum(c.broken for c in CASES) > 800


def test_the_cases_are_the_same_on_every_run() -> None:
    again = all_cases()
    assert [c.data for c in again] == [c.data for c in CASES]
    assert len({c.data for c in CASES}) > 0.9 * len(CASES)


CLI_CASES = ["truncated", "not UTF-8", "wet_robot.max_speed_mps = true", "nested 100000 deep", "harvester on",
             "robots on 10 m"]


@pytest.mark.e2e
def test_wetbed_plan_refuses_them_with_status_2_and_one_line(tmp_path: Path) -> None:
    picked = [next(c for c in CASES if c.broken and word in c.name) for word in CLI_CASES]
    procs = []
    try:
        for i, case in enumerate(picked):
            path = tmp_path / f"case{i}.toml"
            path.write_bytes(case.data)
            procs.append((case, path, subprocess.Popen(
                [sys.executable, "-m", "testbed", "plan", str(path), "--out", str(tmp_path / f"plan{i}.json")],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        for case, path, proc in procs:
            out, err = proc.communicate(timeout=120)
            lines = err.splitlines()
            assert proc.returncode == 2, (case.name, err)
            assert len(lines) == 1 and lines[0].startswith(f"wetbed: {path}: "), (case.name, err)
            assert "Traceback" not in err and not out, (case.name, out)
    finally:
        for _, _, proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
