"""`wetbed sweep SPEC.toml`: every combination of scenarios, schemes, modes, seeds and varied keys on Dask."""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.errors import BadInputError
from testbed.cli.common import EXIT_OK, Subparsers, interruptible, write_json

DESCRIPTION = """\
Run a sweep: every combination of the spec's scenarios, schemes, modes (perfect, centralized,
distributed), seeds, fleet sizes and varied scenario keys is one job, run on dask.distributed:
a LocalCluster of this machine by default, or the scheduler of --cluster (a lab's cluster:
`dask scheduler` on one host, `dask worker tcp://HOST:8786 --resources wetbed-round=1` on each).
Each job's result is DIR/jobs/<hash>.json, the hash over everything that defines the job, so an
interrupted or repeated sweep runs only what is missing. At the end: DIR/sweep.csv (one row per
job), the summary table (also DIR/summary.json) and DIR/sweep.png.

Spec (docs/sweeps.md):
  scenarios = ["scenarios/paper20.toml"]      # beside the spec, else from here
  schemes = ["joint", "sequential"]
  modes = ["perfect", "centralized"]          # default all three
  seeds = [1, 2, 3]                           # default [1]
  robots = [1, 2]                             # optional: fleet sizes (joint, split, single)
  [vary]                                      # optional: dotted scenario keys, each a list
  "noncooperative.count" = [0, 2, 5]
"""


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `sweep` subparser."""
    from testbed.cli.common import RawDescriptionHelpFormatter

    parser = commands.add_parser(name, help="a sweep of scenarios x schemes x modes x seeds x keys, on Dask",
                                 description=DESCRIPTION, formatter_class=RawDescriptionHelpFormatter)
    parser.add_argument("spec", metavar="SPEC.toml", help="the sweep's spec")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT",
                        help="a running Dask scheduler to run the jobs on (default: a LocalCluster here)")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="the LocalCluster's worker processes (default one per core)")
    parser.add_argument("--out", metavar="DIR", help="where jobs/, logs/, sweep.csv and sweep.png go "
                                                      "(default out/SPEC-sweep)")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Check the spec, run what is missing, write sweep.csv, the summary and the figure."""
    from testbed.experiments.sweep import kept_jobs, run_sweep
    from testbed.experiments.sweep_results import cells, job_rows, table_text, write_csv
    from testbed.experiments.sweep_spec import load_spec
    from testbed.viz.figures import plot_sweep
    from testbed.viz.progress import JobsBar

    if args.workers is not None and (args.workers < 1 or args.cluster):
        raise BadInputError("--workers takes a count of at least 1, and only for the LocalCluster (not with --cluster)")
    spec = load_spec(args.spec)
    jobs = spec.jobs()
    out = Path(args.out or f"out/{Path(args.spec).stem}-sweep")
    vary = [k for k, _ in spec.vary]
    kept = kept_jobs(jobs, out)
    bar = JobsBar(len(jobs) - kept, "sweep")
    print(f"{len(jobs)} jobs, {kept} already done ({len(spec.scenarios)} scenarios x {len(spec.schemes)} schemes x {len(spec.modes)} "
          f"modes x {len(spec.seeds)} seeds" + "".join(f" x {len(v)} {k}" for k, v in spec.vary)
          + (f" x {len(spec.robots)} fleet sizes" if spec.robots else "") + f") on "
          f"{args.cluster or 'a LocalCluster'}; results in {out}", flush=True)

    def progress(data: dict, done: int, total: int) -> None:
        value = "-" if data.get("mission_s") is None else f"{data['mission_s']:.1f} s"
        bar.update(done - kept, f"{data['job']['scheme']} {data['job']['mode']} seed {data['job']['seed']}: {value}")

    with interruptible(f"sweep interrupted: the finished jobs are kept in {out / 'jobs'}; run again to go on"):
        docs = run_sweep(jobs, out, cluster=args.cluster, workers=args.workers, progress=progress)
    bar.close()
    rows = job_rows(docs, vary)
    write_csv(out / "sweep.csv", rows, vary)
    summary = cells(rows, vary)
    write_json(out / "summary.json", {"spec": str(args.spec), "jobs": len(rows), "cells": summary})
    print(table_text(summary, vary))
    plot_sweep(summary, list(spec.modes), out / "sweep.png", vary=vary, title=f"{Path(args.spec).stem}: mission time")
    failed = [r for r in rows if not r["completed"] and str(r["note"]).startswith("error")]
    for r in failed[:5]:
        print(f"  job {r['key']} ({r['scheme']} {r['mode']} seed {r['seed']}): {r['note']}")
    print(f"jobs in {out / 'jobs'}, table in {out / 'sweep.csv'}, figure in {out / 'sweep.png'}")
    return EXIT_OK
