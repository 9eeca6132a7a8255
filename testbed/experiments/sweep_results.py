"""A sweep's results as rows: `sweep.csv` (one row per job), the summary by cell and its short table."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Sequence
from pathlib import Path

COLUMNS = ("key", "scenario", "scheme", "robots", "mode", "seed")
MEASURED = ("completed", "mission_s", "energy_j", "satisfied_all", "wet_collisions", "wall_s", "host", "note")


def job_rows(docs: Sequence[dict], vary: Sequence[str]) -> list[dict]:
    """One flat row per job result document: what defines it, each varied key, what it measured."""
    rows = []
    for d in docs:
        job = d["job"]
        row = {"key": d["key"], "scenario": d["scenario"], "scheme": job["scheme"], "robots": job["robots"],
               "mode": job["mode"], "seed": job["seed"]}
        row.update({name: d["vary"].get(name) for name in vary})
        row.update({name: d.get(name) for name in MEASURED})
        rows.append(row)
    return rows


def write_csv(path: str | Path, rows: Sequence[dict], vary: Sequence[str]) -> None:
    """sweep.csv: the rows, columns in a fixed order (what defines the job, the varied keys, the measures)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[*COLUMNS, *vary, *MEASURED])
        writer.writeheader()
        writer.writerows(rows)


def cells(rows: Sequence[dict], vary: Sequence[str]) -> list[dict]:
    """The rows grouped over seeds: per scenario, scheme, fleet size, mode and varied values, how many
    jobs, completed, all harvesters satisfied, mission and energy mean and spread, WET-robot contacts."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["scheme"], r["robots"], r["mode"], *(r[v] for v in vary)), []).append(r)
    out = []
    for key, group in groups.items():
        done = [r for r in group if r["completed"] and r["mission_s"] is not None]
        times = [r["mission_s"] for r in done]
        energy = [r["energy_j"] for r in done if r["energy_j"] is not None]
        out.append({"scenario": key[0], "scheme": key[1], "robots": key[2], "mode": key[3],
                    "vary": dict(zip(vary, key[4:])), "jobs": len(group), "completed": len(done),
                    "satisfied": sum(bool(r["satisfied_all"]) for r in group),
                    "mission_s": statistics.mean(times) if times else None,
                    "sd_s": statistics.pstdev(times) if times else None,
                    "energy_j": statistics.mean(energy) if energy else None,
                    "wet_collisions": sum(r["wet_collisions"] or 0 for r in group)})
    return out


def cell_label(cell: dict) -> str:
    """A cell's scheme, with a fleet's size."""
    return cell["scheme"] if not cell["robots"] else f"{cell['scheme']} x{cell['robots']}"


def table_text(summary: Sequence[dict], vary: Sequence[str]) -> str:
    """The summary as a short text table, one line per cell."""
    width = max([8, *(len(cell_label(c)) for c in summary)])
    extra = "".join(f"  {v:>14}" for v in vary)
    lines = [f"  {'scenario':<10}  {'scheme':<{width}}  {'mode':<11}{extra}  {'done':>5}  {'sat.':>5}  "
             f"{'mission s':>16}  {'energy J':>9}  {'WET coll':>8}"]
    for c in summary:
        values = "".join(f"  {str(c['vary'][v]):>14}" for v in vary)
        mission = "-" if c["mission_s"] is None else f"{c['mission_s']:8.1f} ± {c['sd_s']:5.1f}"
        energy = "-" if c["energy_j"] is None else f"{c['energy_j']:9.0f}"
        lines.append(f"  {c['scenario']:<10}  {cell_label(c):<{width}}  {c['mode']:<11}{values}  "
                     f"{c['completed']:>2}/{c['jobs']:<2}  {c['satisfied']:>2}/{c['jobs']:<2}  {mission:>16}  "
                     f"{energy:>9}  {c['wet_collisions']:>8}")
    return "\n".join(lines)
