"""A sweep's spec (`wetbed sweep SPEC.toml`): scenarios x schemes x modes x seeds x varied keys, each
combination one job named by a hash of everything that defines it (docs/sweeps.md)."""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from planner.errors import BadInputError
from testbed.config.scenario import Scenario, ScenarioError, load, with_overrides

MODES = ("perfect", "centralized", "distributed")
KEYS = ("scenarios", "schemes", "modes", "seeds", "robots", "hil_rounds", "speed", "vary")


@dataclass(frozen=True)
class Job:
    """One cell sample: a scheme, a mode and a seed; for a fleet comparison, the fleet's size."""

    scheme: str
    mode: str
    seed: int
    robots: int = 0  # 0: the scenario's own WET robot(s); N: a fleet of N (Scenario.with_fleet)

    @property
    def label(self) -> str:
        """The row the job belongs to: its scheme, and a fleet's size."""
        return self.scheme if not self.robots else f"{self.scheme} x{self.robots}"


@dataclass(frozen=True)
class SweepJob:
    """Everything that defines one job: the scenario's text, the keys it sets, the job, HIL rounds and
    distributed mode's speed (what a Dask worker needs, and what the job's hash covers)."""

    scenario_text: str
    scenario_file: str
    job: Job
    vary: tuple[tuple[str, Any], ...] = ()
    hil_rounds: int = 2
    speed: float = 10.0
    name: str = field(default="", compare=False)  # the scenario's name, for tables

    @property
    def key(self) -> str:
        """The job's name in `jobs/`: a hash of the scenario text, scheme, mode, seed, fleet size,
        varied keys, HIL rounds, speed and the wetbed version."""
        data = {"scenario": self.scenario_text, "scheme": self.job.scheme, "mode": self.job.mode,
                "seed": self.job.seed, "robots": self.job.robots, "vary": [list(kv) for kv in self.vary],
                "hil_rounds": self.hil_rounds, "speed": self.speed, "wetbed": metadata.version("wetbed")}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]

    def scenario(self) -> Scenario:
        """The job's scenario: the file's text with the varied keys set, and a fleet's starts."""
        from testbed.config.scenario import loads

        base = loads(self.scenario_text, self.scenario_file)
        s = with_overrides(base, dict(self.vary)) if self.vary else base
        return s.with_fleet(self.job.robots) if self.job.robots else s


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: scenario files, schemes, modes, seeds, fleet sizes (none: the scenarios' own robots),
    and scenario keys to vary, each with its values."""

    scenarios: tuple[Path, ...]
    schemes: tuple[str, ...]
    modes: tuple[str, ...] = MODES
    seeds: tuple[int, ...] = (1,)
    robots: tuple[int, ...] = ()
    vary: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    hil_rounds: int = 2
    speed: float = 10.0

    def jobs(self) -> list[SweepJob]:
        """Every combination, scenario by scenario; each scenario checked with every varied value first."""
        out: list[SweepJob] = []
        names = [k for k, _ in self.vary]
        for path in self.scenarios:
            base = load(path)
            own = len(base.wet_robot.homes)
            for values in itertools.product(*(v for _, v in self.vary)):
                vary = tuple(zip(names, values))
                # A scenario of several WET robots is a fleet even where the spec names no sizes.
                for robots in self.robots or (own if own > 1 else 0,):
                    for scheme, mode, seed in itertools.product(self.schemes, self.modes, self.seeds):
                        out.append(SweepJob(base.text, str(path), Job(scheme, mode, seed, robots), vary,
                                            self.hil_rounds, self.speed, base.name))
        return out


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec; every problem is one BadInputError naming the file and the key."""
    file = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BadInputError(f"{file}: cannot read a sweep spec: {exc}") from exc
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise BadInputError(f"{file}: {unknown[0]}: expected one of the sweep's keys ({', '.join(KEYS)})")
    spec = SweepSpec(
        scenarios=tuple(_scenario_path(file, s) for s in _strings(file, data, "scenarios")),
        schemes=tuple(_strings(file, data, "schemes")),
        modes=tuple(_strings(file, data, "modes", list(MODES), choices=MODES)),
        seeds=tuple(_integers(file, data, "seeds", [1], least=0)),
        robots=tuple(_integers(file, data, "robots", [], least=1)),
        vary=_vary(file, data.get("vary", {})),
        hil_rounds=_integers(file, {"hil_rounds": [data.get("hil_rounds", 2)]}, "hil_rounds", least=1)[0],
        speed=_speed(file, data.get("speed", 10.0)))
    _check_scenarios(file, spec)
    _check_schemes(file, spec)
    return spec


def _fail(file: str, key: str, expected: str, got: object) -> BadInputError:
    return BadInputError(f"{file}: {key}: expected {expected}, got {json.dumps(got, default=str)}")


def _strings(file: str, data: Mapping, key: str, default: Sequence[str] | None = None,
             choices: Sequence[str] = ()) -> list[str]:
    raw = data.get(key, default)
    what = f"a non-empty list of {' / '.join(choices) if choices else 'names'}"
    if raw is None:
        raise BadInputError(f"{file}: {key}: expected {what} (the key is required)")
    if not isinstance(raw, list) or not raw or not all(isinstance(v, str) and v for v in raw):
        raise _fail(file, key, what, raw)
    if bad := [v for v in raw if choices and v not in choices]:
        raise _fail(file, key, what, bad[0])
    return list(dict.fromkeys(raw))


def _integers(file: str, data: Mapping, key: str, default: Sequence[int] = (), least: int = 0) -> list[int]:
    raw = data.get(key, list(default))
    what = f"a list of integers of at least {least}"
    if not isinstance(raw, list) or not all(type(v) is int and v >= least for v in raw):
        raise _fail(file, key, what, raw)
    if not raw and default:
        raise _fail(file, key, what, raw)
    return list(dict.fromkeys(raw))


def _speed(file: str, raw: object) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not 0 < raw <= 1000:
        raise _fail(file, "speed", "a number in (0, 1000] (distributed mode's simulated per wall second)", raw)
    return float(raw)


def _vary(file: str, raw: object) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(raw, dict):
        raise _fail(file, "vary", "a table of dotted scenario keys, each a list of values", raw)
    out = []
    for key, values in raw.items():
        if isinstance(values, dict):  # `[vary] noncooperative.count = [...]` without quotes nests tables
            raise _fail(file, f"vary.{key}", 'a list of values (quote a dotted key: "noncooperative.count")',
                        values)
        if not isinstance(values, list) or not values:
            raise _fail(file, f'vary."{key}"', "a non-empty list of values", values)
        out.append((key, tuple(values)))
    return tuple(out)


def _scenario_path(file: str, name: str) -> Path:
    """A scenario file named in the spec: beside the spec, else from the current directory."""
    beside = Path(file).parent / name
    for path in (beside, Path(name)):
        if path.is_file():
            return path
    raise _fail(file, "scenarios", f"scenario files (none at {beside} or {Path(name)})", name)


def _check_scenarios(file: str, spec: SweepSpec) -> None:
    """Every scenario loads, and every combination of varied values gives a valid scenario, for every
    fleet size (before anything runs)."""
    names = [k for k, _ in spec.vary]
    for path in spec.scenarios:
        base = load(path)
        for values in itertools.product(*(v for _, v in spec.vary)):
            try:
                s = with_overrides(base, dict(zip(names, values)), file) if names else base
            except ScenarioError as err:
                raise BadInputError(f"{err} (vary on {path})") from None
            for n in spec.robots:
                s.with_fleet(n)


def _check_schemes(file: str, spec: SweepSpec) -> None:
    """Every scheme exists: a fleet's (joint, split, single, or a scheme to plan regions with) or any other."""
    from planner.schemes import resolve_scheme
    from testbed.experiments.compare import ROWS

    if spec.robots and (unfit := [s for s in spec.schemes if s in ("joint+hil", "uav", "exact")]):
        raise _fail(file, "schemes", "fleet schemes (joint, split, single) or a scheme each robot plans its "
                    "region with, since the spec has robots", unfit[0])
    for scheme in spec.schemes:
        if scheme in ROWS or (spec.robots and scheme in ("joint", "split", "single")):
            continue
        try:
            resolve_scheme(scheme, base_dir=Path.cwd())
        except BadInputError as err:
            raise BadInputError(f"{file}: schemes: {err}") from None
