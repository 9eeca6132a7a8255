"""`wetbed plan` as a user runs it: a real subprocess, real files, clear errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_scenario
from conftest import wetbed as run

from testbed.config.scenario import to_toml

SMALL = small_scenario("small", noncooperative=0)


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(to_toml(SMALL))
    return path


def test_plan_prints_table_writes_json_and_figure(small, tmp_path, plan_validator):
    out, png = tmp_path / "plan.json", tmp_path / "route.png"
    res = run("plan", str(small), "--out", str(out), "--plot", str(png))
    assert res.returncode == 0, res.stderr
    assert "motion s" in res.stdout and "total s" in res.stdout and "min margin" in res.stdout
    plan = json.loads(out.read_text())
    plan_validator.validate(plan)
    assert plan["scenario"] == "small" and plan["scheme"] == "joint"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_with_a_time_limit_and_a_bad_one(small, tmp_path, plan_validator):
    out = tmp_path / "plan.json"
    res = run("plan", str(small), "--time-limit", "0.5", "--out", str(out))
    assert res.returncode == 0, res.stderr
    plan_validator.validate(json.loads(out.read_text()))
    bad = run("plan", str(small), "--time-limit", "0")
    assert bad.returncode == 2 and "--time-limit: expected a positive number of seconds, got '0'" in bad.stderr
    assert "Traceback" not in bad.stderr


@pytest.mark.parametrize("scheme", ["sequential", "visit-each", "fixed", "uav"])
def test_plan_each_scheme(small, tmp_path, scheme, plan_validator):
    out = tmp_path / "plan.json"
    res = run("plan", str(small), "--scheme", scheme, "--out", str(out))
    assert res.returncode == 0, res.stderr
    plan = json.loads(out.read_text())
    plan_validator.validate(plan)
    assert plan["scheme"] == scheme


@pytest.mark.parametrize("change, key", [
    ("[wet_robot]\nstart = [0.5, 0.5]\nmax_speed_mps = -0.2\n", "wet_robot.max_speed_mps"),
    ("[wet_robot]\nstart = [0.5, 0.5]\nmax_sped_mps = 0.2\n", "wet_robot.max_sped_mps"),
])
def test_bad_scenario_is_one_clear_line_and_exit_2(tmp_path, change, key):
    base = to_toml({k: v for k, v in SMALL.items() if k != "wet_robot"})
    path = tmp_path / "bad.toml"
    path.write_text(base + "\n" + change)
    res = run("plan", str(path))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and key in lines[0] and "expected" in lines[0]


def test_missing_and_malformed_files_exit_2(tmp_path):
    res = run("plan", str(tmp_path / "nope.toml"))
    assert res.returncode == 2 and "nope.toml" in res.stderr and "Traceback" not in res.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("name = 'x'\n[area\n")
    res = run("plan", str(broken))
    assert res.returncode == 2 and "broken.toml" in res.stderr and "Traceback" not in res.stderr


def test_fixed_beyond_reach_is_reported_not_a_traceback(tmp_path):
    far = dict(SMALL, area={"size_m": [40.0, 40.0]},
               harvesters={"positions": [[1.5, 2.0], [39.0, 39.0]]})
    path = tmp_path / "far.toml"
    path.write_text(to_toml(far))
    res = run("plan", str(path), "--scheme", "fixed")
    assert res.returncode == 1
    assert "beyond reach" in res.stderr and "harvesters.positions[1]" in res.stderr
    assert "Traceback" not in res.stderr


def test_help_explains_commands_and_schemes():
    res = run("--help")
    assert res.returncode == 0 and "plan" in res.stdout
    assert "physics" not in res.stdout  # the orchestrator's own command
    script = subprocess.run([str(Path(sys.executable).with_name("wetbed")), "--help"], capture_output=True,
                            text=True, timeout=60, check=False)
    assert script.returncode == 0 and script.stdout == res.stdout
    res = run("plan", "--help")
    assert res.returncode == 0
    for word in ("--scheme", "--out", "--plot", "sequential", "visit-each", "exact", "uav", "--list-schemes",
                 "module:function", "file.py:function"):
        assert word in res.stdout


# -- exit statuses: bad input is 2 and one line, a bug is 1 and says so -----------------------------


def one_line(stderr):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wetbed: ") and "Traceback" not in stderr, stderr
    return lines[0]


def test_a_bad_scenario_found_by_the_testbed_exits_2_in_one_line(tmp_path):
    crowded = tmp_path / "crowded.toml"
    crowded.write_text(to_toml({**SMALL, "noncooperative": {"count": 40}}))
    for mode in ("centralized", "distributed"):
        res = run("run", str(crowded), "--mode", mode, "--log", str(tmp_path / "x.mcap"))
        assert res.returncode == 2
        assert "no room on the floor" in one_line(res.stderr)


@pytest.mark.parametrize("args, words", [
    (["run", "--mode", "centralized", "--speed", "0"], "--speed must be positive"),
    (["run", "--mode", "centralized", "--external", "nc0"], "--external and --listen"),
    (["run", "--external", "nc7"], "nc7"),
    (["hil", "--rounds", "0"], "--rounds"),
    (["compare", "--modes", "perfect,gazebo"], "--modes"),
])
def test_bad_flags_exit_2_in_one_line(small, args, words):
    res = run(*args[:1], str(small), *args[1:])
    assert res.returncode == 2
    assert words in one_line(res.stderr)


@pytest.mark.unit
def test_a_bug_exits_1_with_its_traceback_and_says_it_is_wetbeds(small, monkeypatch, capsys):
    import operator

    from testbed import cli

    # A C function raises inside wetbed's own frame: a bug of wetbed's, as a test-file function would
    # be taken for a plug-in's (tests/test_plugins.py).
    monkeypatch.setattr("testbed.cli.plan.summary", operator.truediv)
    assert cli.main(["plan", str(small)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "TypeError: unsupported operand" in err
    last = err.strip().splitlines()[-1]
    assert "bug in wetbed" in last and "please report it" in last and f"wetbed plan {small}" in last
    assert "not a mistake" in last


@pytest.mark.unit
def test_ctrl_c_exits_130_and_says_what_stays(small, tmp_path, monkeypatch, capsys):
    from testbed import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("testbed.experiments.round.execute_round", interrupted)
    log = tmp_path / "run.mcap"
    assert cli.main(["run", str(small), "--mode", "centralized", "--log", str(log)]) == 130
    err = capsys.readouterr().err
    assert f"wetbed: interrupted; the log written so far ({log}) stays readable" in err


@pytest.mark.unit
def test_main_returns_argparse_statuses(capsys):
    from testbed import cli

    assert cli.main(["--help"]) == 0
    assert cli.main(["run", "--mode", "nowhere", "x.toml"]) == 2
    assert "invalid choice" in capsys.readouterr().err


# -- schemes: plug-ins by reference and installed ones, in plan, run, hil and compare -------------

PLUG_IN = '''\
import planner


def each(problem, *, seed):
    return planner.plan_scheme("visit-each", problem, seed=seed)
'''


@pytest.fixture
def plug_in(tmp_path):
    (tmp_path / "my_scheme.py").write_text(PLUG_IN)
    return "my_scheme.py:each"


def test_plan_with_a_plug_in_file_names_it_in_the_plan(small, tmp_path, plug_in, plan_validator):
    res = run("plan", str(small), "--scheme", plug_in, "--out", "plan.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    plan = json.loads((tmp_path / "plan.json").read_text())
    plan_validator.validate(plan)
    assert plan["scheme"] == plug_in
    assert len(plan["stops"]) == len(SMALL["harvesters"]["positions"])  # visit-each's plan


def test_run_with_a_plug_in_in_centralized_mode_and_no_pybullet_banner(small, tmp_path, plug_in):
    res = run("run", str(small), "--mode", "centralized", "--scheme", plug_in, "--log", "run.mcap",
              "--report", "report.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "report.json").read_text())["rounds"][0]["plan"]["scheme"] == plug_in
    assert "build time" not in res.stdout + res.stderr


def test_run_in_distributed_mode_has_no_pybullet_banner_from_any_process(tmp_path):
    scenario = tmp_path / "one.toml"
    scenario.write_text(to_toml({**SMALL, "noncooperative": {"count": 1}}))
    res = run("run", str(scenario), "--speed", "20", "--log", str(tmp_path / "run.mcap"))
    assert res.returncode == 0, res.stderr
    assert "measured s" in res.stdout
    assert "build time" not in res.stdout + res.stderr


def test_hil_first_round_from_a_plug_in_then_joint(small, tmp_path, plug_in):
    res = run("hil", str(small), "--mode", "centralized", "--rounds", "2", "--scheme", plug_in,
              "--log-dir", "hil", "--report", "hil.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rounds = json.loads((tmp_path / "hil.json").read_text())["rounds"]
    assert [r["plan"]["scheme"] for r in rounds] == [plug_in, "joint"]


def test_compare_takes_schemes_with_a_plug_in(small, tmp_path, plug_in):
    res = run("compare", str(small), "--seeds", "1", "--modes", "perfect", "--schemes", f"joint,{plug_in},uav",
              "--out", "cmp", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert list(json.loads((tmp_path / "cmp" / "compare.json").read_text())["schemes"]) == ["joint", plug_in, "uav"]
    assert plug_in in res.stdout


@pytest.mark.parametrize("args, words", [
    (["plan", "--scheme", "nope"], "unknown scheme 'nope'"),
    (["plan", "--scheme", "my_scheme.py:missing"], "has no 'missing'"),
    (["plan", "--scheme", "missing.py:each"], "no file"),
    (["plan", "--scheme", "no_such_module:each"], "no module named 'no_such_module'"),
    (["run", "--scheme", "uav", "--mode", "centralized"], "perfect-case"),
    (["hil", "--scheme", "uav", "--mode", "centralized"], "perfect-case"),
    (["run", "--scheme", "nope", "--mode", "centralized"], "unknown scheme 'nope'"),
    (["compare", "--schemes", "joint,nope", "--modes", "perfect"], "unknown scheme 'nope'"),
])
def test_a_bad_scheme_exits_2_in_one_line_before_anything_starts(small, tmp_path, plug_in, args, words):
    res = run(args[0], str(small), *args[1:], cwd=tmp_path)
    assert res.returncode == 2
    assert words in one_line(res.stderr)
    assert res.stdout == ""  # nothing planned, nothing run


def test_list_schemes_shows_builtins_and_installed_ones(small, tmp_path):
    site = tmp_path / "site"
    dist = site / "wetbed_test_schemes-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: wetbed-test-schemes\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[wetbed.schemes]\ntest-each = test_schemes:each\n")
    (site / "test_schemes.py").write_text(PLUG_IN)
    env = {**os.environ, "PYTHONPATH": str(site)}
    res = run("plan", "--list-schemes", env=env)
    assert res.returncode == 0, res.stderr
    rows = {line.split()[0]: line.split()[1] for line in res.stdout.splitlines()[1:] if line.startswith("  ")}
    assert dict.fromkeys(("joint", "sequential", "visit-each", "fixed", "exact", "uav"), "built-in").items() \
        <= rows.items()
    assert rows["test-each"] == "wetbed-test-schemes"
    res = run("plan", str(small), "--scheme", "test-each", "--out", str(tmp_path / "p.json"), env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "p.json").read_text())["scheme"] == "test-each"


def test_plan_needs_a_scenario_or_list_schemes():
    res = run("plan")
    assert res.returncode == 2
    assert "SCENARIO" in one_line(res.stderr)


@pytest.mark.unit
def test_compare_rows_are_the_experiments():
    from testbed.cli.compare import ROWS
    from testbed.experiments import compare

    assert ROWS == compare.ROWS


@pytest.mark.unit
def test_the_quick_demo_is_smaller_than_the_full_one(tmp_path):
    from testbed.cli.demo import steps

    quick = dict(steps(tmp_path, full=False, seeds=None))
    full = dict(steps(tmp_path, full=True, seeds=None))
    assert list(quick) == ["plan", "centralized round", "HIL rounds, distributed", "comparison"] == list(full)

    def flag(argv, name):
        return argv[argv.index(name) + 1]

    hil, compare = quick["HIL rounds, distributed"], quick["comparison"]
    assert flag(hil, "--mode") == "distributed" and int(flag(hil, "--rounds")) >= 2
    assert int(flag(compare, "--seeds")) < int(flag(full["comparison"], "--seeds"))
    assert "distributed" in flag(full["comparison"], "--modes")


def test_plan_of_a_fleet_writes_plan2_and_its_figure(tmp_path):
    import jsonschema
    from conftest import SCHEMAS

    path = tmp_path / "fleet.toml"
    path.write_text(to_toml(small_scenario("fleet", noncooperative=0, wet_robot={"starts": [[0.5, 0.5], [4.5, 4.5]]})))
    out, png = tmp_path / "fleet.json", tmp_path / "fleet.png"
    res = run("plan", str(path), "--out", str(out), "--plot", str(png))
    assert res.returncode == 0, res.stderr
    assert "wet0" in res.stdout and "wet1" in res.stdout and "makespan" in res.stdout
    plan = json.loads(out.read_text())
    jsonschema.Draft202012Validator(json.loads((SCHEMAS / "wetbed.plan2.json").read_text())).validate(plan)
    assert plan["scheme"] == "joint" and [t["start"] for t in plan["tours"]] == [[0.5, 0.5], [4.5, 4.5]]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    split = run("plan", str(path), "--scheme", "split", "--out", str(tmp_path / "split.json"))
    assert split.returncode == 0, split.stderr
    assert plan["predicted"]["makespan_s"] <= json.loads((tmp_path / "split.json").read_text())[
        "predicted"]["makespan_s"] + 1e-9
    # What does not drive a fleet yet refuses it, in one line naming the key, before anything starts.
    # The scheme comparison of single robots refuses a fleet, in one line naming the key and --fleet.
    refused = run("compare", str(path), "--seeds", "1")
    assert refused.returncode == 2 and "wet_robot.starts" in refused.stderr and "--fleet" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1


def test_run_of_a_fleet_in_centralized_mode(tmp_path, report_validator):
    path = tmp_path / "fleet.toml"
    path.write_text(to_toml(small_scenario("fleet", noncooperative=1, wet_robot={"starts": [[0.5, 0.5], [4.5, 4.5]]})))
    report, log = tmp_path / "report.json", tmp_path / "fleet.mcap"
    res = run("run", str(path), "--mode", "centralized", "--log", str(log), "--report", str(report))
    assert res.returncode == 0, res.stderr
    assert "wet0:1" in res.stdout and "wet1:1" in res.stdout and "satisfied 4/4" in res.stdout
    document = json.loads(report.read_text())
    report_validator.validate(document)
    assert [r["id"] for r in document["rounds"][0]["robots"]] == ["wet0", "wet1"]
    replayed = run("replay", str(log))
    assert replayed.returncode == 0 and "wet1:1" in replayed.stdout, replayed.stderr


def test_compare_by_fleet_size(small, tmp_path):
    out = tmp_path / "cmp"
    res = run("compare", str(small), "--fleet", "1,2", "--modes", "perfect", "--seeds", "1", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "makespan by fleet size" in res.stdout
    schemes = json.loads((out / "compare.json").read_text())["schemes"]
    assert list(schemes) == ["joint x1", "joint x2", "split x1", "split x2"]
    one, two = (schemes[f"joint x{n}"]["perfect"]["mission_s"]["mean"] for n in (1, 2))
    assert two < one and schemes["joint x2"]["perfect"]["mission_s"]["mean"] <= schemes["split x2"]["perfect"][
        "mission_s"]["mean"] + 1e-9
    assert (out / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for bad in (["--fleet", "0"], ["--fleet", "2", "--schemes", "uav"]):
        refused = run("compare", str(small), *bad, "--out", str(out))
        assert refused.returncode == 2 and "--fleet" in refused.stderr, (bad, refused.stderr)
