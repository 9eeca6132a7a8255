"""The `wetbed` command line (also `python -m testbed`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from planner.plan import Plan, plan_to_json
from planner.problem import Problem
from planner.schemes import SCHEMES
from testbed.config.scenario import Scenario, ScenarioError, load

EXIT_OK, EXIT_FAULT, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
MODES = ("distributed", "centralized")
COMPARE_MODES = ("perfect", "centralized", "distributed")

DESCRIPTION = """\
wetbed: an emulator of a multi-robot testbed for robotic wireless energy transfer.

A WET robot carrying a directional RF transmitter charges energy harvesters on a floor while
other robots move around it. `wetbed plan` computes its charging policy (anchors, visiting
order, beam and dwell time at each anchor) from a TOML scenario; `wetbed run` executes it in
the PyBullet testbed (centralized, or distributed: every robot its own process on Zenoh) and
measures what really happens; `wetbed replay` rebuilds a round from its MCAP log; `wetbed hil`
refits the models from each round's log and plans again; `wetbed compare` compares the schemes;
`wetbed demo` runs the paper's scenario end to end.
"""

RUN_HELP = """Plan, then execute one round in the PyBullet testbed and measure it: mission time per leg
against the plan, the energy every harvester really received (integrated from true poses),
collisions and clearance. Writes an MCAP log of everything (viewable in Foxglove), a report
(wetbed.report/1 JSON) if asked, and a figure of the driven routes over the planned one.

Modes: centralized runs physics and every robot in one process with perfect state and one
clock (the Gazebo of the paper); distributed runs every robot as its own process on Zenoh.
Exit status: 0 when the round completed, 1 on a fault (the report is still written), 2 on
bad input.
"""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wetbed", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    plan = commands.add_parser(
        "plan", help="global planning only (the perfect case): print, save and draw a plan",
        description="Plan the WET robot's mission: which anchors to stop at, in which order, "
                    "which beams to use there and for how long, so that every harvester gets "
                    "its energy in the least mission time (motion + charging), under the "
                    "planner's models. Prints a summary table.")
    plan.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see CONTRACTS.md)")
    plan.add_argument("--scheme", choices=SCHEMES, default="joint",
                      help="joint (default): K-Chebyshev DBSCAN candidates + local search; "
                           "sequential: k-means anchors, visit all; visit-each: stop beside "
                           "every harvester; fixed: never leave the start; exact: the MILP of "
                           "problem P over the K-Chebyshev candidates (small instances); uav: "
                           "the joint plan flown at the UAV's speed")
    plan.add_argument("--seed", type=int, help="override the scenario's seed")
    plan.add_argument("--out", metavar="PLAN.json", help="write the plan (wetbed.plan/1 JSON)")
    plan.add_argument("--plot", metavar="ROUTE.png", help="draw the route figure")

    run = commands.add_parser("run", help="one round in the testbed: plan, execute, measure",
                              description=RUN_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see CONTRACTS.md)")
    run.add_argument("--mode", choices=MODES, default="distributed",
                     help="distributed (default): every robot its own process on Zenoh; centralized: "
                          "one process, perfect state, one clock")
    run.add_argument("--scheme", choices=[s for s in SCHEMES if s != "uav"], default="joint",
                     help="planning scheme (as for `wetbed plan`; the UAV is a perfect-case scheme only)")
    run.add_argument("--seed", type=int, help="override the scenario's seed (planning and testbed)")
    run.add_argument("--speed", type=float, default=10.0, metavar="X",
                     help="distributed mode: simulated time runs X times wall time (default 10)")
    run.add_argument("--external", metavar="ID,...", default="",
                     help="distributed mode: robots started by hand with `wetbed agent`")
    run.add_argument("--listen", metavar="ENDPOINT", help="distributed mode: Zenoh router endpoint")
    run.add_argument("--log", metavar="RUN.mcap",
                     help="MCAP log (default: out/SCENARIO-MODE-seedN.mcap)")
    run.add_argument("--report", metavar="REPORT.json", help="write the report (wetbed.report/1 JSON)")
    run.add_argument("--plot", metavar="ROUTE.png",
                     help="figure of driven against planned routes (default: beside the log, .png)")
    run.add_argument("--gui", action="store_true", help="centralized mode: open PyBullet's own viewer")

    hil = commands.add_parser(
        "hil", help="hardware-in-the-loop rounds: plan, execute, refit the models from the log, re-plan",
        description="Run HIL rounds: each round plans with the models as refitted from the previous "
                    "rounds' logs (measured legs become edges of the motion-time model, the rest scaled by "
                    "a fitted factor; channel and harvester curves fitted to the logged power samples; "
                    "candidate anchors refined), executes the plan in the testbed and writes its own log. "
                    "Stops after --rounds, or when the plan stops changing (after at least two rounds).")
    hil.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see CONTRACTS.md)")
    hil.add_argument("--mode", choices=MODES, default="distributed", help="as for `wetbed run`")
    hil.add_argument("--rounds", type=int, default=3, help="at most this many rounds (default 3)")
    hil.add_argument("--seed", type=int, help="override the scenario's seed")
    hil.add_argument("--speed", type=float, default=10.0, metavar="X", help="distributed mode's speed")
    hil.add_argument("--from-log", metavar="LOG.mcap", help="start from a recorded round's measurements")
    hil.add_argument("--log-dir", metavar="DIR", help="one log per round (default out/SCENARIO-hil-MODE)")
    hil.add_argument("--report", metavar="REPORT.json", help="write the report (every round)")
    hil.add_argument("--plot", metavar="HIL.png", help="routes and mission time per round "
                                                        "(default LOG_DIR/hil.png)")

    comp = commands.add_parser(
        "compare", help="the scheme comparison: table, JSON and a bar chart (the paper's Fig. 5)",
        description="Compare fixed, visit-each, sequential, joint, joint with HIL, exact (small instances) "
                    "and the UAV: in the perfect case (the plan's prediction), in centralized and in "
                    "distributed mode (the UAV in the perfect case only); mission time mean and spread over "
                    "the seeds, and energy spent. Perfect and centralized jobs run in parallel processes.")
    comp.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see CONTRACTS.md)")
    comp.add_argument("--seeds", type=int, default=5, help="seeds 1..N (default 5)")
    comp.add_argument("--out", metavar="DIR", help="where compare.json, compare.png and the logs go "
                                                    "(default out/SCENARIO-compare)")
    comp.add_argument("--modes", default=",".join(COMPARE_MODES), metavar="M,...",
                      help="which of perfect,centralized,distributed (default all three)")
    comp.add_argument("--hil-rounds", type=int, default=2, help="HIL rounds for joint+hil (default 2)")
    comp.add_argument("--speed", type=float, default=10.0, metavar="X", help="distributed mode's speed")

    demo = commands.add_parser(
        "demo", help="the paper scenario end to end: plan, HIL rounds, comparison, every figure",
        description="Run paper20 end to end with nothing to configure: the joint plan and its figure, a "
                    "centralized round, HIL rounds in distributed mode, and the scheme comparison; every "
                    "figure, report and log goes into one folder, listed at the end.")
    demo.add_argument("--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--seeds", type=int, default=2, help="seeds for the comparison (default 2)")

    agent = commands.add_parser(
        "agent", help="one robot's process, for a run started with --external",
        description="Run one robot of a distributed round in this process (another terminal or another "
                    "host). It connects to the orchestrator's Zenoh router, takes its configuration from "
                    "it, and runs until the round ends; `wetbed run --external ID` prints the command.")
    agent.add_argument("--role", choices=("wet", "noncooperative"), required=True)
    agent.add_argument("--id", required=True, dest="robot_id", help="robot id: wet0, nc0, nc1, ...")
    agent.add_argument("--connect", required=True, metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    agent.add_argument("--run", required=True, metavar="NAME", help="the run's name, as the orchestrator prints it")
    replay = commands.add_parser(
        "replay", help="rebuild the report from a log alone, draw it, or publish it again on Zenoh",
        description="Read a round's MCAP log (also one whose writer was killed: it is read up to its last "
                    "flush, and said to be truncated) and rebuild the report from it alone (--report), draw "
                    "every robot's trajectory and the harvesters' energy over time (--plot), or publish its "
                    "topics again on Zenoh at their original pace (--republish; topic /a/b on key "
                    "wetbed/<run>/a/b) for any subscriber. Without options it prints the round's summary.")
    replay.add_argument("log", metavar="LOG.mcap")
    replay.add_argument("--report", metavar="REPORT.json", help="write the rebuilt report (wetbed.report/1)")
    replay.add_argument("--plot", metavar="TRAJ.png", help="trajectories over the arena and energy over time")
    replay.add_argument("--republish", action="store_true", help="publish the log on Zenoh again; Ctrl-C stops")
    replay.add_argument("--speed", type=float, default=1.0, metavar="X", help="--republish X times faster")
    replay.add_argument("--listen", metavar="ENDPOINT", default="tcp/127.0.0.1:7447",
                        help="--republish: the Zenoh router endpoint subscribers connect to "
                             "(default tcp/127.0.0.1:7447)")
    replay.add_argument("--run", metavar="NAME", help="--republish: the run name in the keys (default: the log's)")
    replay.add_argument("--wait", type=float, default=2.0, metavar="S",
                        help="--republish: seconds given to subscribers to connect before the first message")

    physics = commands.add_parser("physics", help="the physics server of a distributed round (started by "
                                                  "the orchestrator)")
    physics.add_argument("--connect", required=True, metavar="ENDPOINT")
    physics.add_argument("--run", required=True, metavar="NAME")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.command == "agent":
        from testbed.runners.distributed import agent_main

        return agent_main(args.role, args.robot_id, args.connect, args.run)
    if args.command == "physics":
        from testbed.runners.distributed import physics_main

        return physics_main(args.connect, args.run)
    if args.command == "replay":
        return _replay(args)
    if args.command == "demo":
        return _demo(args)
    try:
        scenario = load(args.scenario)
    except ScenarioError as err:
        return _error(str(err), EXIT_BAD_INPUT)
    if args.command == "plan":
        return _plan(scenario, args)
    if args.command == "run":
        return _run(scenario, args)
    if args.command == "hil":
        return _hil(scenario, args)
    if args.command == "compare":
        return _compare(scenario, args)
    return EXIT_FAULT


def _planned(scenario: Scenario, problem: Problem, scheme: str) -> tuple[Plan | None, int]:
    """The scheme's plan, or None and the exit status after saying why there is none."""
    from planner.allocation import UnreachableHarvesterError
    from planner.baselines import BeyondReachError
    from planner.schemes import plan_scheme

    try:
        return plan_scheme(scheme, problem), EXIT_OK
    except BeyondReachError as err:
        return None, _error(f"{scenario.path}: scheme {scheme}: {err}", EXIT_FAULT)
    except UnreachableHarvesterError as err:
        return None, _error(f"{scenario.path}: {err}", EXIT_BAD_INPUT)


def _plan(scenario: Scenario, args: argparse.Namespace) -> int:
    problem = scenario.problem()
    if args.seed is not None:
        problem = dataclasses.replace(problem, seed=args.seed)
    plan, status = _planned(scenario, problem, args.scheme)
    if plan is None:
        return status
    print(summary(problem, plan))
    if args.out:
        _write_json(args.out, plan_to_json(plan, scenario.name))
        print(f"plan written to {args.out}")
    if args.plot:
        from testbed.viz.figures import plot_plan

        plot_plan(problem, plan, args.plot, title=f"{scenario.name}: {plan.scheme}")
        print(f"route figure written to {args.plot}")
    return EXIT_OK


def _run(scenario: Scenario, args: argparse.Namespace) -> int:
    from testbed.experiments.round import execute_round
    from testbed.runners.orchestrator import RoundSetupError

    external = [e for e in args.external.split(",") if e]
    if args.mode == "centralized" and (external or args.listen):
        return _error("--external and --listen are for --mode distributed", EXIT_BAD_INPUT)
    if args.speed <= 0:
        return _error(f"--speed must be positive, got {args.speed:g}", EXIT_BAD_INPUT)
    seed = scenario.seed if args.seed is None else args.seed
    problem = dataclasses.replace(scenario.problem(), seed=seed)
    plan, status = _planned(scenario, problem, args.scheme)
    if plan is None:
        return status
    log = args.log or f"out/{scenario.name}-{args.mode}-seed{seed}.mcap"
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    plan_json = plan_to_json(plan, scenario.name)
    print(summary(problem, plan))
    status = EXIT_OK
    try:
        record = execute_round(scenario, plan_json, mode=args.mode, seed=seed, log_path=log, gui=args.gui,
                               speed=args.speed, external=external, listen=args.listen)
    except RoundSetupError as err:
        return _error(str(err), EXIT_FAULT)
    except ValueError as err:
        return _error(str(err), EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        print(f"\nwetbed: interrupted; the log written so far ({log}) stays readable", file=sys.stderr)
        return EXIT_INTERRUPTED
    from testbed.log.report import leg_table, report

    document = report(scenario.name, args.mode, seed, [record])
    entry = document["rounds"][0]
    print(f"\nround 1, {args.mode} mode: planned against measured")
    print(leg_table(entry))
    print(_round_line(entry))
    if not record.completed:
        print(f"wetbed: round fault: {record.fault}", file=sys.stderr)
        status = EXIT_FAULT
    if args.report:
        _write_json(args.report, document)
        print(f"report written to {args.report}")
    figure = args.plot or str(Path(log).with_suffix(".png"))
    _plot_run(scenario, entry, args.mode, log, figure)
    print(f"log written to {log}; route figure written to {figure}")
    return status


def _hil(scenario: Scenario, args: argparse.Namespace) -> int:
    from planner.allocation import UnreachableHarvesterError
    from testbed.experiments.hil import run_hil
    from testbed.log.reader import LogError
    from testbed.log.report import report
    from testbed.runners.orchestrator import RoundSetupError

    if args.rounds < 1:
        return _error(f"--rounds must be at least 1, got {args.rounds}", EXIT_BAD_INPUT)
    seed = scenario.seed if args.seed is None else args.seed
    log_dir = Path(args.log_dir or f"out/{scenario.name}-hil-{args.mode}")
    try:
        result = run_hil(scenario, mode=args.mode, rounds=args.rounds, seed=seed, log_dir=log_dir,
                         from_log=args.from_log, speed=args.speed,
                         announce=lambda text: print(text, flush=True))
    except LogError as err:
        return _error(str(err), EXIT_BAD_INPUT)
    except UnreachableHarvesterError as err:
        return _error(f"{scenario.path}: {err}", EXIT_BAD_INPUT)
    except RoundSetupError as err:
        return _error(f"{err}; the logs of earlier rounds are in {log_dir}", EXIT_FAULT)
    except KeyboardInterrupt:
        print(f"\nwetbed: interrupted; the logs written so far ({log_dir}) stay readable", file=sys.stderr)
        return EXIT_INTERRUPTED
    document = report(scenario.name, args.mode, seed, [r.record for r in result.rounds])
    print(f"\n{len(result.rounds)} HIL rounds in {args.mode} mode ({result.stopped})")
    print(f"  {'round':>5}  {'stops':>5}  {'planned s':>9}  {'measured s':>10}  {'motion s':>8}  {'satisfied':>9}")
    for entry in document["rounds"]:
        print(f"  {entry['round']:>5}  {len(entry['plan']['stops']):>5}  {entry['plan']['predicted']['total_s']:9.1f}"
              f"  {entry['mission_s']:10.1f}  {entry['motion_s']:8.1f}  "
              f"{sum(entry['satisfied']):>4}/{len(entry['satisfied'])}")
    if args.report:
        _write_json(args.report, document)
        print(f"report written to {args.report}")
    from testbed.viz.figures import plot_hil

    figure = args.plot or str(log_dir / "hil.png")
    plot_hil(scenario.area.size_m, scenario.harvester_array(), document["rounds"], figure,
             title=f"{scenario.name}: HIL rounds in {args.mode} mode")
    print(f"logs in {log_dir}; figure written to {figure}")
    return EXIT_OK if all(r.record.completed for r in result.rounds) else EXIT_FAULT


def _compare(scenario: Scenario, args: argparse.Namespace) -> int:
    from testbed.experiments.compare import compare, summarise, table_text
    from testbed.viz.figures import plot_compare

    modes = [m for m in args.modes.split(",") if m]
    unknown = [m for m in modes if m not in COMPARE_MODES]
    if unknown or not modes or args.seeds < 1:
        return _error(f"--modes takes {','.join(COMPARE_MODES)} and --seeds at least 1", EXIT_BAD_INPUT)
    out = Path(args.out or f"out/{scenario.name}-compare")
    out.mkdir(parents=True, exist_ok=True)

    def progress(outcome, done: int, total: int) -> None:
        j = outcome.job
        value = "-" if outcome.mission_s is None else f"{outcome.mission_s:.1f} s"
        print(f"  [{done:>3}/{total}] {j.scheme:<11} {j.mode:<11} seed {j.seed}: {value} {outcome.note}",
              flush=True)

    try:
        outcomes = compare(scenario, seeds=args.seeds, modes=modes, out_dir=out, hil_rounds=args.hil_rounds,
                           speed=args.speed, progress=progress)
    except KeyboardInterrupt:
        print("\nwetbed: comparison interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    summary = summarise(outcomes)
    print(f"\n{scenario.name}: mission time (mean ± spread over {args.seeds} seeds) and energy spent")
    print(table_text(summary, modes))
    _write_json(str(out / "compare.json"), {"scenario": scenario.name, "seeds": args.seeds, "modes": modes,
                                             "schemes": summary})
    plot_compare(summary, modes, out / "compare.png", title=f"{scenario.name}: mission time by scheme "
                                                             f"({args.seeds} seeds)")
    print(f"table in {out / 'compare.json'}, chart in {out / 'compare.png'}, logs in {out / 'logs'}")
    return EXIT_OK


def _demo(args: argparse.Namespace) -> int:
    root = Path(__file__).resolve().parents[2]
    scenario_path = root / "scenarios" / "paper20.toml"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = [
        ("plan", ["plan", str(scenario_path), "--out", str(out / "plan.json"), "--plot", str(out / "plan.png")]),
        ("centralized round", ["run", str(scenario_path), "--mode", "centralized", "--log",
                               str(out / "centralized.mcap"), "--report", str(out / "centralized.json"),
                               "--plot", str(out / "centralized.png")]),
        ("HIL rounds, distributed", ["hil", str(scenario_path), "--mode", "distributed", "--rounds", "3",
                                     "--log-dir", str(out / "hil"), "--report", str(out / "hil.json"),
                                     "--plot", str(out / "hil.png")]),
        ("comparison", ["compare", str(scenario_path), "--seeds", str(args.seeds), "--out", str(out / "compare")]),
    ]
    for title, argv in steps:
        print(f"\n=== {title}: wetbed {' '.join(argv)}", flush=True)
        status = main(argv)
        if status not in (EXIT_OK,):
            print(f"wetbed demo: step '{title}' ended with status {status}", file=sys.stderr)
            return status
    print(f"\nDone. Everything is in {out}/:")
    for name, what in [("plan.png", "the joint plan's route, beams and dwell"),
                       ("centralized.png", "the plan driven in centralized mode"),
                       ("hil.png", "HIL rounds in distributed mode: routes and mission time per round"),
                       ("compare/compare.png", "mission time by scheme and mode"),
                       ("*.json", "plan and reports"),
                       ("*.mcap, hil/*.mcap", "logs: open them in Foxglove, or `wetbed replay`")]:
        print(f"  {name:<22} {what}")
    return EXIT_OK


def _replay(args: argparse.Namespace) -> int:
    from testbed.log.reader import LogError, read_log
    from testbed.log.replay import record_from_log
    from testbed.log.report import leg_table, report

    try:
        log = read_log(args.log)
        record = record_from_log(log)
    except (LogError, ValueError) as err:
        return _error(str(err), EXIT_BAD_INPUT)
    run = log.run
    if log.truncated:
        print(f"wetbed: {args.log} is truncated: read up to {log.last_time_s or 0.0:.1f} s simulated "
              f"(its writer was stopped before closing it)", file=sys.stderr)
    mode = run.get("mode", "centralized")
    document = report(str(record.plan.get("scenario", "")), mode if mode in MODES else "centralized",
                      int(run.get("seed", 0)), [record])
    entry = document["rounds"][0]
    print(f"{args.log}: {mode} round {record.round} of {entry['plan'].get('scenario', '?')}, seed {run.get('seed')}")
    print(leg_table(entry))
    print(_round_line(entry))
    if args.report:
        _write_json(args.report, document)
        print(f"report written to {args.report}")
    if args.plot:
        from testbed.config.scenario import loads
        from testbed.viz.figures import plot_replay

        scenario = loads(log.scenario_text or "", args.log) if log.scenario_text else None
        plot_replay(log, entry, args.plot, area_m=scenario.area.size_m if scenario else None,
                    harvesters=scenario.harvester_array() if scenario else None)
        print(f"figure written to {args.plot}")
    if args.republish:
        return _republish(log, args, str(run.get("run") or run.get("name") or "replay"))
    return EXIT_OK


def _republish(log, args: argparse.Namespace, run_name: str) -> int:
    from testbed.log.replay import republish
    from testbed.transport.bus import Bus

    if args.speed <= 0:
        return _error(f"--speed must be positive, got {args.speed:g}", EXIT_BAD_INPUT)
    name = args.run or run_name
    print(f"republishing on {args.listen} as wetbed/{name}/... at x{args.speed:g}; Ctrl-C stops", flush=True)
    try:
        with Bus.router(name, [args.listen]) as bus:
            time.sleep(max(args.wait, 0.0))
            sent = republish(log, bus.publish, speed=args.speed)
    except KeyboardInterrupt:
        print("\nwetbed: republishing stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"{sent} messages republished")
    return EXIT_OK


def _round_line(entry: dict) -> str:
    """Energy, collisions and speed of one round on one line."""
    energy = np.asarray(entry["energy_j"])
    least = f"{energy.min() * 1e3:.1f} mJ" if len(energy) else "-"
    return (f"  harvesters satisfied {sum(entry['satisfied'])}/{len(entry['satisfied'])} "
            f"(least {least}), WET-robot collisions {entry['collisions']['wet_robot']} "
            f"(all robots {entry['collisions']['total']}), min clearance {entry['min_clearance_m']:.3f} m, "
            f"{entry['sim_s']:.1f} s simulated in {entry['wall_s']:.1f} s (x{entry['realtime_factor']:.1f})")


def _plot_run(scenario: Scenario, entry: dict, mode: str, log: str, path: str) -> None:
    from testbed.log.reader import read_log
    from testbed.viz.figures import plot_run

    recorded = read_log(log)
    trajectories = {i: recorded.poses(i) for i in recorded.robot_ids()}
    ratio = np.asarray(entry["energy_j"]) / scenario.harvesters.requirement_j
    plot_run(scenario.area.size_m, scenario.harvester_array(), entry["plan"], trajectories, path,
             title=f"{scenario.name}: {entry['plan']['scheme']} plan driven in {mode} mode"
             f"\nmission {entry['mission_s']:.1f} s (planned {entry['plan']['predicted']['total_s']:.1f} s)",
             energy_ratio=ratio)


def _error(text: str, status: int) -> int:
    """Say what went wrong on one line of stderr; the exit status to return."""
    print(f"wetbed: {text}", file=sys.stderr)
    return status


def summary(problem: Problem, plan: Plan) -> str:
    """A short human-readable table of one plan."""
    from planner.baselines import mission_energy_j

    margin = np.min(plan.energy_j / problem.requirement_j) - 1.0
    margin = 0.0 if abs(margin) < 5e-5 else margin  # solver tolerance, not a shortfall
    title = f"{problem.name}: scheme {plan.scheme}, {len(plan.anchors)} stops, {len(problem.harvesters)} harvesters"
    lines = [title]
    lines.append(f"  {'stop':>4}  {'anchor (m)':>14}  dwell per beam (s)")
    for i, (anchor, dwell) in enumerate(zip(plan.anchors, plan.dwell_s, strict=True)):
        beams = ", ".join(f"beam {n}: {s:.1f}" for n, s in enumerate(dwell) if s > 0)
        lines.append(f"  {i + 1:>4}  ({anchor[0]:5.2f}, {anchor[1]:5.2f})  {beams}")
    header = ["stops", "motion s", "charging s", "total s", "energy J", "min margin", "solve s"]
    values = [f"{len(plan.anchors)}", f"{plan.motion_s:.2f}", f"{plan.charging_s:.2f}",
              f"{plan.total_s:.2f}", f"{mission_energy_j(problem, plan):.0f}", f"{margin:+.2%}",
              f"{plan.solve_s:.2f}"]
    widths = [max(len(h), len(v)) for h, v in zip(header, values, strict=True)]
    lines.append("  " + "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    lines.append("  " + "  ".join(v.rjust(w) for v, w in zip(values, widths, strict=True)))
    return "\n".join(lines)


def _write_json(path: str, data: dict) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data, indent=2) + "\n")
