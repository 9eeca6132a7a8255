"""The scheme comparison (the paper's Fig. 5): every scheme in the perfect case and in the testbed, over seeds.

Rows: fixed transmitter, visit-each, sequential, joint without HIL, joint with HIL, exact (small instances
only) and the UAV (perfect case only). Columns: the perfect case (the plan's own prediction), centralized
mode and distributed mode; mission time mean and spread over the seeds, and energy spent (the robot's
motion power, or the UAV's propulsion power, times its mission time). The jobs are a sweep on Dask
(testbed.experiments.sweep): in parallel on a LocalCluster or any scheduler, distributed rounds no more
at once than a host's cores hold.
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from planner.allocation import UnreachableHarvesterError
from planner.plan import Plan, plan_to_json
from planner.schemes import plan_scheme
from testbed.config.scenario import Scenario
from testbed.experiments.sweep_spec import Job, SweepJob
from testbed.log.report import RoundRecord

ROWS = ("fixed", "visit-each", "sequential", "joint", "joint+hil", "exact", "uav")
FLEET_ROWS = ("joint", "split")  # a fleet comparison's schemes: planned together, or region by region
MODES = ("perfect", "centralized", "distributed")
EXACT_MAX_HARVESTERS = 30  # the MILP is tried up to this size, with EXACT_LIMIT_S
EXACT_LIMIT_S = 60.0


@dataclass(frozen=True)
class Outcome:
    """What one job measured: mission seconds and energy spent, or why there is none."""

    job: Job
    mission_s: float | None
    energy_j: float | None
    satisfied: bool | None = None
    note: str = ""
    completed: bool = False
    wet_collisions: int | None = None  # a round's contacts of the WET robot(s); None in the perfect case
    report: dict | None = None  # a round's report (docs/formats.md), or the perfect case's plan summary


def jobs_for(scenario: Scenario, seeds: int, modes: Sequence[str], schemes: Sequence[str] = ROWS) -> list[Job]:
    """Every (scheme, mode, seed) the comparison needs; `schemes` are ROWS' names or any scheme's."""
    rows = [r for r in schemes if r != "exact" or len(scenario.harvesters.positions) <= EXACT_MAX_HARVESTERS]
    out: list[Job] = []
    for scheme in rows:
        for mode in modes:
            if scheme == "uav" and mode != "perfect":
                continue
            if scheme == "fixed" and mode == "distributed":
                # The robot never leaves the start: nothing the distributed mode adds acts on it, and
                # its round is the longest of all (its whole charging time); centralized shows it.
                continue
            out.extend(Job(scheme, mode, seed) for seed in range(1, seeds + 1))
    return out


def fleet_jobs(seeds: int, modes: Sequence[str], sizes: Sequence[int],
               schemes: Sequence[str] = FLEET_ROWS) -> list[Job]:
    """Every (scheme, fleet size, mode, seed) of a fleet comparison, by scheme then size."""
    return [Job(scheme, mode, seed, n) for scheme in schemes for n in sizes for mode in modes
            for seed in range(1, seeds + 1)]


def run_job(job: SweepJob, log_dir: str) -> Outcome:
    """Execute one job (on a Dask worker or in this process); a distributed round whose processes
    did not come up is tried once more, then reported as not run."""
    from testbed.runners.orchestrator import RoundSetupError

    try:
        return _run_job(job, log_dir)
    except RoundSetupError:
        pass
    try:
        return _run_job(job, log_dir)
    except RoundSetupError as err:
        return Outcome(job.job, None, None, None, f"round did not start (twice): {err}")


def _run_job(sweep: SweepJob, log_dir: str) -> Outcome:
    scenario, job = sweep.scenario(), sweep.job
    if job.robots:
        return _run_fleet_job(scenario, job, log_dir, sweep.speed)
    problem = dataclasses.replace(scenario.problem(), seed=job.seed)
    power = scenario.uav.power_w if job.scheme == "uav" else scenario.wet_robot.motion_power_w
    log = str(Path(log_dir) / f"{job.scheme}-{job.mode}-seed{job.seed}-{sweep.key[:8]}.mcap")
    try:
        if job.scheme == "joint+hil":
            return _run_hil_job(scenario, sweep, log_dir, power)
        if job.scheme == "exact":
            from planner.anchors import candidate_anchors, exact_candidates
            from planner.exact import solve_exact

            plan = solve_exact(problem, exact_candidates(candidate_anchors(problem)), time_limit_s=EXACT_LIMIT_S)
        else:
            plan = plan_scheme(job.scheme, problem)
    except UnreachableHarvesterError as err:
        return Outcome(job, None, None, None, f"beyond reach: {err}")
    if job.mode == "perfect":
        return Outcome(job, plan.total_s, plan.total_s * power, True, completed=True,
                       report={"plan": plan_to_json(plan, scenario.name)})
    from testbed.experiments.round import execute_round

    record = execute_round(scenario, plan, mode=job.mode, seed=job.seed,
                           log_path=log, speed=sweep.speed, show_progress=False)
    return _measured(job, scenario, [record], power)


def _run_hil_job(scenario: Scenario, sweep: SweepJob, log_dir: str, power: float) -> Outcome:
    """HIL rounds; the perfect case of HIL is what its last plan predicts under the ideal models."""
    from planner.plan import make_plan
    from testbed.experiments.hil import run_hil

    job = sweep.job
    mode = "centralized" if job.mode == "perfect" else job.mode
    result = run_hil(scenario, mode=mode, rounds=sweep.hil_rounds, seed=job.seed,
                     log_dir=Path(log_dir) / f"hil-{job.mode}-seed{job.seed}-{sweep.key[:8]}", speed=sweep.speed,
                     show_progress=False)
    if job.mode != "perfect":
        return _measured(job, scenario, [r.record for r in result.rounds], power)
    last = result.rounds[-1]
    assert isinstance(last.plan, Plan)  # one WET robot here: fleets compare by fleet size
    problem = dataclasses.replace(scenario.problem(), seed=job.seed)
    ideal = make_plan(problem, "joint+hil", last.plan.anchors, last.plan.dwell_s)
    return Outcome(job, ideal.total_s, ideal.total_s * power, True, completed=True,
                   report={"plan": plan_to_json(ideal, scenario.name)})


def _run_fleet_job(scenario: Scenario, job: Job, log_dir: str, speed: float) -> Outcome:
    """One fleet job: the fleet plan's makespan (perfect) or a round's; energy is motion power times
    every robot's mission."""
    import numpy as np

    from planner.fleet import FLEET_SCHEMES, plan_fleet
    from planner.fleet_plan import fleet_to_json

    problem = dataclasses.replace(scenario.problem(), seed=job.seed)
    starts = np.array(scenario.wet_robot.homes, float)
    power = scenario.wet_robot.motion_power_w
    try:
        plan = plan_fleet(problem, starts, job.scheme) if job.scheme in FLEET_SCHEMES else \
            plan_fleet(problem, starts, "split", region_scheme=job.scheme)
    except UnreachableHarvesterError as err:
        return Outcome(job, None, None, None, f"beyond reach: {err}")
    if job.mode == "perfect":
        return Outcome(job, plan.makespan_s, power * plan.robots_total_s, True, completed=True,
                       report={"plan": fleet_to_json(plan, scenario.name)})
    from testbed.experiments.round import execute_round

    log = str(Path(log_dir) / f"{job.scheme}-x{job.robots}-{job.mode}-seed{job.seed}.mcap")
    record = execute_round(scenario, plan, mode=job.mode, seed=job.seed, log_path=log, speed=speed,
                           show_progress=False)
    return _measured(job, scenario, [record], power)


def _measured(job: Job, scenario: Scenario, records: Sequence[RoundRecord], power_w: float) -> Outcome:
    """What the last of a job's rounds measured: mission (a fleet's makespan), energy spent (motion
    power times every robot's mission), harvesters satisfied, the WET robots' contacts; the report of all."""
    from testbed.log.report import report

    record = records[-1]
    satisfied = bool((record.energy_j >= record.requirement_j * (1 - 1e-6)).all())
    done = record.completed
    return Outcome(job, record.mission_s if done else None, power_w * record.robots_mission_s if done else None,
                   satisfied, "" if done else f"fault: {record.fault}", completed=done,
                   wet_collisions=int(record.collisions["wet_robot"]),
                   report=report(scenario.name, job.mode, job.seed, records))


def compare(scenario: Scenario, *, seeds: int, modes: Sequence[str] = MODES, out_dir: str | Path | None = None,
            hil_rounds: int = 2, speed: float = 10.0, workers: int | None = None, cluster: str | None = None,
            progress: Callable[[Outcome, int, int], None] | None = None,
            schemes: Sequence[str] = ROWS, fleet: Sequence[int] = ()) -> list[Outcome]:
    """Every job of the comparison (with `fleet`, of each scheme at each fleet size) as a sweep on Dask
    (testbed.experiments.sweep): a LocalCluster of `workers`, or the scheduler at `cluster`; the jobs
    already in `out_dir/jobs/` are not run again."""
    from testbed.experiments.sweep import outcome_of, run_sweep

    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="wetbed-compare-"))
    jobs = fleet_jobs(seeds, modes, fleet, schemes) if fleet else jobs_for(scenario, seeds, modes, schemes)
    file = scenario.path or f"{scenario.name}.toml"
    sweep = [SweepJob(scenario.text, file, job, (), hil_rounds, speed, scenario.name) for job in jobs]
    told = None if progress is None else (lambda data, done, total: progress(outcome_of(data), done, total))
    return [outcome_of(data) for data in run_sweep(sweep, out, cluster=cluster, workers=workers, progress=told)]


def summarise(outcomes: Sequence[Outcome]) -> dict:
    """Per scheme (in the outcomes' order) and mode: mean and spread of mission time and energy, and how
    many seeds succeeded."""
    table: dict[str, dict[str, dict]] = {}
    for scheme in dict.fromkeys(o.job.label for o in outcomes):
        for mode in MODES:
            cell = [o for o in outcomes if o.job.label == scheme and o.job.mode == mode]
            if not cell:
                continue
            times = [o.mission_s for o in cell if o.mission_s is not None]
            energy = [o.energy_j for o in cell if o.energy_j is not None]
            table.setdefault(scheme, {})[mode] = {
                "seeds": len(cell), "completed": len(times),
                "mission_s": {"mean": statistics.mean(times) if times else None,
                              "sd": statistics.pstdev(times) if len(times) > 1 else 0.0 if times else None,
                              "values": times},
                "energy_j": {"mean": statistics.mean(energy) if energy else None},
                "all_satisfied": all(o.satisfied for o in cell if o.satisfied is not None),
                "notes": sorted({o.note for o in cell if o.note}),
            }
    return table


def table_text(summary: dict, modes: Sequence[str]) -> str:
    """The comparison as a short text table."""
    width = max([11, *map(len, summary)])  # a plug-in's name is its reference, often longer
    head = f"  {'scheme':<{width}}" + "".join(f"  {m + ' s':>18}" for m in modes) + f"  {'energy J':>9}"
    lines = [head]
    for scheme, cells in summary.items():
        row = f"  {scheme:<{width}}"
        for mode in modes:
            cell = cells.get(mode)
            if cell is None:
                row += f"  {'-':>18}"
            elif cell["mission_s"]["mean"] is None:
                row += f"  {'beyond reach' if any('beyond' in n for n in cell['notes']) else 'failed':>18}"
            else:
                row += f"  {cell['mission_s']['mean']:10.1f} ± {cell['mission_s']['sd']:5.1f}"
        # Energy in the most realistic mode measured.
        last = next((cells[m] for m in reversed(modes) if m in cells and cells[m]["energy_j"]["mean"] is not None),
                    None)
        row += f"  {last['energy_j']['mean']:9.0f}" if last else f"  {'-':>9}"
        lines.append(row)
    return "\n".join(lines)
