"""`wetbed replay`: the report rebuilt from the log alone, figures, republishing on Zenoh, bad logs."""

import json
import signal
import subprocess
import sys
import threading
import time

import jsonschema
import numpy as np
import pytest
from conftest import default_sigint, small_scenario, wait_until

from testbed.config.scenario import to_toml
from testbed.log.reader import read_log
from testbed.log.recorder import schema
from testbed.transport.bus import Bus, endpoint, free_port

SMALL = small_scenario("small-replay", seed=2)


def wetbed(*args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, check=False)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    (d / "small.toml").write_text(to_toml(SMALL))
    res = wetbed("run", "small.toml", "--mode", "centralized", "--log", "run.mcap", "--report", "run.json", cwd=d)
    assert res.returncode == 0, res.stderr
    return d


def test_replay_rebuilds_the_runs_report_from_the_log_alone(run_dir, report_validator):
    res = wetbed("replay", "run.mcap", "--report", "replayed.json", cwd=run_dir)
    assert res.returncode == 0, res.stderr
    original = json.loads((run_dir / "run.json").read_text())
    replayed = json.loads((run_dir / "replayed.json").read_text())
    report_validator.validate(replayed)
    assert replayed == original
    assert "mission" in res.stdout and "planned s" in res.stdout


def test_every_logged_message_validates_against_its_schema(run_dir):
    log = read_log(run_dir / "run.mcap")
    validators = {}
    checked = 0
    for topic, messages in log.messages.items():
        name = log.schemas[topic]
        validators.setdefault(name, jsonschema.Draft202012Validator(schema(name)))
        for _, msg in messages[:: max(1, len(messages) // 50)]:
            validators[name].validate(msg)
            checked += 1
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log"} <= set(validators)
    assert checked > 200


def test_replay_draws_trajectories_and_energy(run_dir):
    res = wetbed("replay", "run.mcap", "--plot", "traj.png", cwd=run_dir)
    assert res.returncode == 0, res.stderr
    assert (run_dir / "traj.png").read_bytes()[:4] == b"\x89PNG"


def test_a_truncated_log_is_read_to_its_last_flush_and_said_so(run_dir):
    data = (run_dir / "run.mcap").read_bytes()
    cut = run_dir / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = wetbed("replay", "cut.mcap", "--report", "cut.json", cwd=run_dir)
    assert res.returncode == 0, res.stderr
    assert "truncated" in res.stderr and "s simulated" in res.stderr
    entry = json.loads((run_dir / "cut.json").read_text())["rounds"][0]
    assert entry["completed"] is False and "log ends at" in entry["fault"]
    assert entry["sim_s"] > 1.0


@pytest.mark.parametrize("content", [b"", b"this is not an MCAP file at all\n" * 10])
def test_an_empty_or_foreign_file_is_exit_2_with_its_name(tmp_path, content):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    res = wetbed("replay", str(bad), cwd=tmp_path)
    assert res.returncode == 2
    assert "bad.mcap" in res.stderr and "Traceback" not in res.stderr


def test_republish_replays_the_topics_on_zenoh_at_their_pace_and_stops_on_ctrl_c(run_dir):
    port = free_port()
    speed = 4.0
    log = read_log(run_dir / "run.mcap")
    received = []
    lock = threading.Lock()
    proc = subprocess.Popen([sys.executable, "-m", "testbed", "replay", "run.mcap", "--republish", "--speed",
                             str(speed), "--listen", endpoint(port), "--run", "rp", "--wait", "3"],
                            cwd=run_dir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)  # noqa: PLW1509
    try:
        # The client keeps trying until the replay's router is up.
        with Bus.client("rp", endpoint(port), timeout_s=20.0) as bus:
            def on_pose(topic, msg):
                with lock:
                    received.append((time.monotonic(), topic, msg))
            bus.subscribe("/truth/wet0/pose", on_pose)
            # Two wall seconds of poses (30 Hz of log time at 4 times its pace), then Ctrl-C mid-replay.
            assert wait_until(lambda: len(received) >= 240, 30.0), len(received)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "stopped" in err and "Traceback" not in err
    assert len(received) > 20
    # The same messages as in the log, in order, at the log's pace divided by the speed.
    logged = [m for _, m in log.topic("/truth/wet0/pose")]
    first = logged.index(received[0][2])
    assert [m for _, _, m in received] == logged[first:first + len(received)]
    log_t = np.array([t for t, _ in log.topic("/truth/wet0/pose")][first:first + len(received)])
    wall_t = np.array([t for t, _, _ in received])
    assert np.allclose(np.diff(wall_t).sum(), np.diff(log_t).sum() / speed, rtol=0.15)
