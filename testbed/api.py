"""wetbed's Python API: the commands' work as functions over typed values (docs/api.md).

Heavy parts (PyBullet, Zenoh, the planner's search) are imported only when a function needs them,
so `import testbed` stays cheap and loads neither PyBullet nor Zenoh.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from planner.errors import BadInputError
from planner.plan import Plan
from planner.plan import plan_to_json as _plan_to_json
from testbed.config.scenario import Scenario, load

if TYPE_CHECKING:
    from testbed.experiments.compare import Outcome
    from testbed.experiments.hil import HilResult
    from testbed.log.reader import Log
    from testbed.log.report import RoundRecord

MODES = ("distributed", "centralized")
ScenarioLike = Scenario | str | Path


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (TOML); a problem raises a ScenarioError naming file and key."""
    return load(path)


def _scenario(scenario: ScenarioLike) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load(scenario)


def _seed(scenario: Scenario, seed: int | None) -> int:
    return scenario.seed if seed is None else int(seed)


def make_plan(scenario: ScenarioLike, scheme: str = "joint", seed: int | None = None) -> Plan:
    """The plan of a scheme (built-in, installed, or 'module:function' / 'file.py:function') for a scenario."""
    from planner.schemes import plan_scheme

    scenario = _scenario(scenario)
    return plan_scheme(scheme, scenario.problem(), seed=_seed(scenario, seed))


def plan_to_json(plan: Plan) -> dict:
    """The plan as a `wetbed.plan/1` document."""
    return _plan_to_json(plan)


def plan_from_json(scenario: ScenarioLike, data: Mapping) -> Plan:
    """A `wetbed.plan/1` document for this scenario as the typed plan (its predictions as written)."""
    return _scenario(scenario).plan_from_json(data)


def _check_mode(mode: str, speed: float) -> None:
    if mode not in MODES:
        raise BadInputError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if speed <= 0:
        raise BadInputError(f"speed must be positive, got {speed:g}")


def run_round(scenario: ScenarioLike, plan: Plan | Mapping, *, mode: str = "distributed",
              seed: int | None = None, log: str | Path | None = None, speed: float = 10.0,
              progress: bool = False, live: str | None = None) -> RoundRecord:
    """Execute one round of a plan in the testbed and return what it measured; `live` (HOST:PORT): serve
    it over Foxglove's WebSocket protocol while it runs (it needs `log`: the view is the log's stream).

    The record has the report's round fields as attributes (completed, fault, mission_s, satisfied,
    collisions, min_clearance_m, realtime_factor, legs, ...) and `to_json()` for the report entry."""
    from testbed.experiments.round import execute_round

    scenario = _scenario(scenario)
    _check_mode(mode, speed)
    if live is not None:
        from testbed.viz.live import check_free

        if log is None:
            raise BadInputError("live= serves the round's log as it is written: give log= too")
        check_free(live)
    typed = plan if isinstance(plan, Plan) else scenario.plan_from_json(plan)
    if log is not None:
        Path(log).parent.mkdir(parents=True, exist_ok=True)
    return execute_round(scenario, typed, mode=mode, seed=_seed(scenario, seed),
                         log_path=None if log is None else str(log), speed=speed, show_progress=progress,
                         live=live)


def run_hil(scenario: ScenarioLike, *, mode: str = "distributed", rounds: int = 3, seed: int | None = None,
            log_dir: str | Path = "out/hil", from_log: str | Path | None = None, speed: float = 10.0,
            progress: bool = False) -> HilResult:
    """Hardware-in-the-loop rounds: plan, execute, refit the models from the round's log, plan again."""
    from testbed.config.roster import check_agent_classes
    from testbed.experiments.hil import run_hil as hil

    scenario = _scenario(scenario)
    _check_mode(mode, speed)
    if rounds < 1:
        raise BadInputError(f"rounds must be at least 1, got {rounds}")
    check_agent_classes(scenario)
    return hil(scenario, mode=mode, rounds=rounds, seed=_seed(scenario, seed), log_dir=log_dir,
               from_log=None if from_log is None else str(from_log), speed=speed, show_progress=progress)


@dataclass(frozen=True)
class Comparison:
    """The scheme comparison: every job's outcome, the summary per scheme and mode, and its table."""

    outcomes: tuple[Outcome, ...]
    summary: dict[str, Any]
    table: str


def run_compare(scenario: ScenarioLike, *, seeds: int = 3,
                modes: Sequence[str] = ("perfect", "centralized", "distributed"),
                out_dir: str | Path | None = None, speed: float = 10.0, cluster: str | None = None,
                workers: int | None = None) -> Comparison:
    """Every scheme in the perfect case and in the testbed, over seeds (the paper's Fig. 5), as a sweep
    on Dask (a LocalCluster of `workers`, or the scheduler at `cluster`)."""
    from testbed.experiments.compare import MODES as COMPARE_MODES
    from testbed.experiments.compare import compare, summarise, table_text

    scenario = _scenario(scenario)
    unknown = [m for m in modes if m not in COMPARE_MODES]
    if unknown or seeds < 1:
        raise BadInputError(f"modes must be among {', '.join(COMPARE_MODES)} and seeds at least 1, "
                            f"got modes {list(modes)} and seeds {seeds}")
    outcomes = compare(scenario, seeds=seeds, modes=modes, out_dir=out_dir, speed=speed, cluster=cluster,
                       workers=workers)
    summary = summarise(outcomes)
    return Comparison(tuple(outcomes), summary, table_text(summary, modes))


@dataclass(frozen=True)
class Sweep:
    """A sweep's results: every job's result document (jobs/<hash>.json), one flat row per job (the
    columns of sweep.csv), and the cells over seeds with their table."""

    results: tuple[dict, ...]
    rows: tuple[dict, ...]
    cells: tuple[dict, ...]
    table: str


def run_sweep(spec: str | Path, *, out_dir: str | Path, cluster: str | None = None,
              workers: int | None = None) -> Sweep:
    """Every job of a sweep spec (docs/sweeps.md) on Dask; the jobs already in `out_dir/jobs/` are kept."""
    from testbed.experiments.sweep import run_sweep as run
    from testbed.experiments.sweep_results import cells, job_rows, table_text
    from testbed.experiments.sweep_spec import load_spec

    loaded = load_spec(spec)
    vary = [k for k, _ in loaded.vary]
    results = run(loaded.jobs(), out_dir, cluster=cluster, workers=workers)
    rows = job_rows(results, vary)
    summary = cells(rows, vary)
    return Sweep(tuple(results), tuple(rows), tuple(summary), table_text(summary, vary))


def read_log(path: str | Path) -> Log:
    """An MCAP log of a round, whole or as much as a killed writer left (`Log.truncated`)."""
    from testbed.log.reader import read_log as read

    return read(path)


def report_from_log(path: str | Path) -> dict:
    """The `wetbed.report/1` document of the round a log holds, rebuilt from the log alone."""
    from testbed.log.replay import record_from_log
    from testbed.log.report import report

    log = read_log(path)
    record = dataclasses.replace(record_from_log(log), log=str(path))
    mode = log.run.get("mode", "centralized")
    return report(str(record.plan.get("scenario", "")), mode if mode in MODES else "centralized",
                  int(log.run.get("seed", 0)), [record])
