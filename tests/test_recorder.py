"""The MCAP log: every topic against its schema, metadata, crash safety under a real SIGKILL, bad files."""

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from planner.plan import plan_to_json
from planner.schemes import plan_scheme
from testbed.log.messages import CmdVel, Estimate, RoundEvent, UwbFix
from testbed.log.reader import Log, LogError, read_log
from testbed.log.recorder import SCHEMA_FILES, Recorder, _encode, pose_dict, pose_json, schema
from testbed.log.recorder_process import PipedRecorder, RecorderDiedError

ROOT = Path(__file__).resolve().parents[1]
# The reference the project copies its format schemas from, when it lies beside the repository.
REFERENCE_SCHEMAS = ROOT.parent / "shared" / "schemas"

RUN = {
    "name": "test-run",
    "mode": "distributed",
    "seed": 7,
    "versions": {"wetbed": "0.1.0", "python": "3.11"},
    "processes": [{"name": "physics", "pid": 4242}, {"name": "wet0", "pid": 4243}],
}
SCENARIO_TEXT = 'name = "tiny"\n[area]\nsize_m = [4.0, 3.0]\n'


@pytest.fixture(scope="module")
def real_plan(paper20):
    """A real wetbed.plan/1 document from the planner (the fast visit-each scheme)."""
    return plan_to_json(plan_scheme("visit-each", paper20.problem()), paper20.name)


def write_every_topic(path: Path, plan: dict, recorder=Recorder) -> None:
    """A short log with at least one message on every topic of the contract."""
    with recorder(path, scenario_text=SCENARIO_TEXT, run=RUN) as rec:
        anchors = [s["anchor"] for s in plan["stops"]]
        rec.scene(0.0, (10.0, 10.0), [(1.0, 2.0), (1.3, 2.4)], anchors,
                  [plan["start"], *anchors, plan["start"]], plan["start"])
        rec.plan(0.0, plan)
        rec.round_event(0.0, 1, "start", None, "")
        rec.event(0.0, "INFO", "round 1 started")
        for k in range(60):
            t = k / 30
            for i, rid in enumerate(["wet0", "nc0", "nc1"]):
                rec.pose(t, rid, 1.0 + 0.01 * k, 2.0 + i, 0.05 * k - 1.0)
            if k % 3 == 0:
                rec.uwb(t, "wet0", t + 0.0123, 1.01 + 0.01 * k, 2.02, k == 9)
                rec.estimate(t, "wet0", t + 0.0123, 1.0, 2.0, 0.2, 0.0, 0.1, np.array([[0.01, 0.001], [0.001, 0.02]]))
                rec.cmd_vel(t, "wet0", t + 0.0125, 0.2, -0.1)
                rec.harvester_power(t, np.array([8.2e-3, 0.0]), [3.855e-3, 0.0])
            if k % 30 == 0:
                rec.harvester_energy(t, [np.float32(0.001 * k), 0.0])
        rec.round_event(1.0, 1, "arrive", 0, "anchor 0")
        rec.round_event(1.1, 1, "dwell_start", 0, "beam 1")
        rec.event(1.5, "WARNING", "collision wet0-nc1")
        rec.event(1.6, 4, "fault: nc1 lost")
        rec.round_event(1.9, 1, "fault", None, "nc1 lost")


def test_every_topic_round_trips_and_validates(tmp_path, real_plan, plan_validator):
    path = tmp_path / "run.mcap"
    write_every_topic(path, real_plan)
    log = read_log(path)
    assert not log.truncated
    assert log.robot_ids() == ["nc0", "nc1", "wet0"]
    expected = {
        "/scene": "foxglove.SceneUpdate", "/plan": "wetbed.plan/1", "/round": "wetbed.RoundEvent",
        "/events": "foxglove.Log", "/harvesters/energy": "wetbed.HarvesterEnergy",
        "/harvesters/power": "wetbed.HarvesterPower", "/robots/wet0/uwb": "wetbed.UwbFix",
        "/robots/wet0/estimate": "wetbed.Estimate", "/robots/wet0/cmd_vel": "wetbed.CmdVel",
        **{f"/truth/{r}/pose": "foxglove.PoseInFrame" for r in ("wet0", "nc0", "nc1")},
    }
    assert log.schemas == expected
    validators = {name: jsonschema.validators.validator_for(schema(name))(schema(name)) for name in SCHEMA_FILES}
    for v in validators.values():
        v.check_schema(v.schema)
    for topic, name in expected.items():
        assert log.topic(topic), topic
        for _, msg in log.topic(topic):
            validators[name].validate(msg)
    plan_validator.validate(log.topic("/plan")[0][1])
    assert log.topic("/plan")[0][1] == real_plan

    # mcap's own reader agrees: schemas by exact name and encoding, log time in ns, same payloads.
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == set(expected.values())
        assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
        assert all(c.message_encoding == "json" for c in summary.channels.values())
        for s in summary.schemas.values():
            assert json.loads(s.data) == schema(s.name)
        count = 0
        for sch, channel, message in reader.iter_messages():
            assert sch.name == expected[channel.topic]
            assert message.log_time == message.publish_time
            validators[sch.name].validate(json.loads(message.data))
            count += 1
    assert count == sum(len(v) for v in log.messages.values())
    assert summary.statistics.message_count == count


def test_message_contents(tmp_path, real_plan):
    path = tmp_path / "run.mcap"
    write_every_topic(path, real_plan)
    log = read_log(path)
    t, pose = log.topic("/truth/nc0/pose")[31]
    assert t == pytest.approx(31 / 30)
    assert pose["frame_id"] == "world"
    assert pose["timestamp"] == {"sec": 1, "nsec": round(31 / 30 * 1e9) - 1_000_000_000}
    assert pose["pose"]["position"] == {"x": pytest.approx(1.31), "y": 3.0, "z": 0.0}
    poses = log.poses("nc0")
    assert poses.shape == (60, 4)
    yaw = 0.05 * np.arange(60) - 1.0
    assert np.allclose(poses[:, 3], np.arctan2(np.sin(yaw), np.cos(yaw)))
    assert np.allclose(poses[:, 0], np.arange(60) / 30)
    assert log.poses("nobody").shape == (0, 4)
    levels = [m["level"] for _, m in log.topic("/events")]
    assert levels == [2, 3, 4]
    assert all(m["name"] == "wetbed" for _, m in log.topic("/events"))
    events = [(m["event"], m["stop"]) for _, m in log.topic("/round")]
    assert events == [("start", None), ("arrive", 0), ("dwell_start", 0), ("fault", None)]
    assert log.topic("/harvesters/energy")[1][1]["energy_j"] == [pytest.approx(0.03), 0.0]
    assert log.topic("/robots/wet0/uwb")[3][1]["outlier"] is True
    assert log.topic("/robots/wet0/estimate")[0][1]["cov_xy"] == [[0.01, 0.001], [0.001, 0.02]]
    entities = {e["id"]: e for e in log.topic("/scene")[0][1]["entities"]}
    assert set(entities) == {"arena", "obstacles", "harvesters", "anchors", "route", "start"}
    assert entities["obstacles"]["cubes"] == [] and entities["obstacles"]["triangles"] == []
    assert all(e["frame_id"] == "world" and e["lifetime"] == {"sec": 0, "nsec": 0} for e in entities.values())
    assert len(entities["harvesters"]["cylinders"]) == 2
    assert len(entities["anchors"]["spheres"]) == len(real_plan["stops"])
    assert len(entities["route"]["lines"][0]["points"]) == len(real_plan["stops"]) + 2
    assert log.last_time_s == pytest.approx(59 / 30)
    assert log.topics()[0] == "/scene"


def test_typed_messages_log_as_the_typed_methods_do_and_read_back_typed(tmp_path):
    fix = UwbFix(0.5, 1.0, 2.0, True)
    estimate = Estimate(0.5, 1.0, 2.0, 0.1, 0.0, 0.3, ((0.01, 0.001), (0.001, 0.02)))
    with Recorder(tmp_path / "methods.mcap", scenario_text="", run={}) as rec:
        rec.uwb(0.1, "wet0", 0.5, 1.0, 2.0, True)
        rec.estimate(0.1, "wet0", 0.5, 1.0, 2.0, 0.1, 0.0, 0.3, np.array([[0.01, 0.001], [0.001, 0.02]]))
        rec.cmd_vel(0.2, "nc0", 0.6, 0.2, -0.1)
        rec.round_event(0.3, 1, "arrive", 0, "anchor 0")
    with Recorder(tmp_path / "typed.mcap", scenario_text="", run={}) as rec:
        rec.record(0.1, UwbFix.topic("wet0"), fix)
        rec.record(0.1, Estimate.topic("wet0"), estimate)
        rec.record(0.2, CmdVel.topic("nc0"), CmdVel(0.6, 0.2, -0.1))
        rec.record(0.3, RoundEvent.TOPIC, RoundEvent(1, "arrive", 0, "anchor 0"))
    assert messages(tmp_path / "typed.mcap") == messages(tmp_path / "methods.mcap")
    log = read_log(tmp_path / "typed.mcap")
    assert log.typed("/robots/wet0/uwb", UwbFix) == [(pytest.approx(0.1), fix)]
    assert log.typed("/robots/wet0/estimate", Estimate) == [(pytest.approx(0.1), estimate)]
    assert log.typed("/robots/nobody/uwb", UwbFix) == []
    with pytest.raises(LogError, match="wetbed.Estimate messages, not wetbed.UwbFix"):
        log.typed("/robots/wet0/estimate", UwbFix)


def test_metadata_scenario_and_run(tmp_path, real_plan):
    path = tmp_path / "run.mcap"
    write_every_topic(path, real_plan)
    log = read_log(path)
    assert log.metadata["scenario"] == {"text": SCENARIO_TEXT}
    assert log.scenario_text == SCENARIO_TEXT
    assert all(isinstance(v, str) for v in log.metadata["run"].values())
    assert log.metadata["run"]["name"] == "test-run"
    assert log.run == RUN
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["scenario"]["text"] == SCENARIO_TEXT
    assert json.loads(meta["run"]["processes"]) == RUN["processes"]


def test_fast_pose_encoding_is_exactly_json():
    rng = np.random.default_rng(3)
    cases = [(0, 0.0, 0.0, 0.0), (1_999_999_999, 1e-7, -3.5e16, math.pi), (2**40, np.float32(1.5), np.int64(2), -7)]
    cases += [(int(t), *xyz) for t, xyz in zip(rng.integers(0, 10**13, 50), rng.normal(0, 10, (50, 3)))]
    for args in cases:
        assert pose_json(*args) == _encode(pose_dict(*args)).encode()
        json.loads(pose_json(*args))
    assert b"NaN" in pose_json(0, float("nan"), 0.0, 0.0)


@pytest.mark.parametrize("ours, reference", [("wetbed.plan.json", "plan.schema.json"),
                                              ("wetbed.plan2.json", "plan2.schema.json"),
                                              ("wetbed.report.json", "report.schema.json")])
def test_vendored_format_schemas_match_the_reference(ours, reference):
    if not (REFERENCE_SCHEMAS / reference).exists():
        pytest.skip("the reference schemas are not beside the repository")
    vendored = ROOT / "testbed" / "schemas" / ours
    assert json.loads(vendored.read_text()) == json.loads((REFERENCE_SCHEMAS / reference).read_text())


def test_foxglove_schemas_are_self_contained():
    for name in ("foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log"):
        text = json.dumps(schema(name))
        assert schema(name)["title"] == name
        assert "$ref" not in text


def test_flush_puts_the_open_chunk_on_disk(tmp_path):
    """Writer.flush() is what crash safety rests on: after it the file alone holds every message."""
    path = tmp_path / "open.mcap"
    rec = Recorder(path, scenario_text="", run={}, flush_every_s=1.0)
    try:
        for k in range(40):  # 0 .. 1.3 s: the message at 1.0 s flushes
            rec.pose(k / 30, "wet0", 0.0, 0.0, 0.0)
        log = read_log(path)
        assert log.truncated
        times = [t for t, _ in log.topic("/truth/wet0/pose")]
        assert times == pytest.approx([k / 30 for k in range(31)])
        rec.flush()
        assert len(read_log(path).topic("/truth/wet0/pose")) == 40
    finally:
        rec.close()
    assert not read_log(path).truncated


CHILD = textwrap.dedent("""
    import sys, time
    from testbed.log.recorder import Recorder
    rec = Recorder(sys.argv[1], scenario_text="name = 'crash'", run={"name": "crash"}, flush_every_s=1.0)
    for k in range(300):  # 10 simulated seconds at 30 Hz: it is killed long before the end
        t = k / 30
        for rid in ("wet0", "nc0"):
            rec.pose(t, rid, 0.01 * k, 1.0, 0.0)
        print(k, flush=True)
        time.sleep(0.004)
    print("done", flush=True)
    time.sleep(60)
""")


def test_sigkill_loses_at_most_about_one_simulated_second(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        written = -1
        for line in child.stdout:
            if line.strip() == "done":
                break
            written = int(line)
            if written >= 80:  # 2.67 s: past two flushes, in the middle of a chunk
                break
        child.send_signal(signal.SIGKILL)
        rest, _ = child.communicate(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    assert "done" not in rest, "the child finished before it was killed"
    written = max([written, *(int(s) for s in rest.split())])
    last_written_s = written / 30

    log = read_log(path)
    assert log.truncated
    assert log.scenario_text == "name = 'crash'"
    for rid in ("wet0", "nc0"):
        times = [t for t, _ in log.topic(f"/truth/{rid}/pose")]
        assert times == pytest.approx([k / 30 for k in range(len(times))])  # a gapless prefix
    assert log.last_time_s >= last_written_s - 1.0 - 1 / 30 - 1e-9
    assert log.last_time_s <= last_written_s + 1e-9


def test_a_file_cut_anywhere_reads_as_a_prefix_or_fails_cleanly(tmp_path):
    """Whatever length a killed writer left, read_log gives a gapless prefix or a LogError, never a crash."""
    full = tmp_path / "full.mcap"
    with Recorder(full, scenario_text="cut", run={"name": "cut"}, flush_every_s=0.5) as rec:
        for k in range(60):
            rec.pose(k / 30, "wet0", 0.01 * k, 0.0, 0.0)
            rec.event(k / 30, "INFO", f"step {k}")
    data = full.read_bytes()
    whole = read_log(full)
    cut = tmp_path / "cut.mcap"
    recovered = set()
    for n in [*range(200), *range(200, len(data), 71)]:
        cut.write_bytes(data[:n])
        try:
            log = read_log(cut)
        except LogError as err:
            assert n < 200 and "cut.mcap" in str(err)
            continue
        assert log.truncated
        for topic, entries in log.messages.items():
            assert entries == whole.topic(topic)[: len(entries)]
        recovered.add(len(log.topic("/truth/wet0/pose")))
    assert recovered >= {0, 16, 31, 46}  # a chunk ends with the first message at or past each 0.5 s


def test_not_mcap_and_empty_files_raise_log_error_naming_the_file(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("this is not an MCAP file at all\n")
    short = tmp_path / "short.mcap"
    short.write_bytes(b"\x89MC")
    for p in (empty, text, short, tmp_path / "missing.mcap"):
        with pytest.raises(LogError, match=p.name):
            read_log(p)


def test_close_twice_and_exception_in_with_block(tmp_path):
    path = tmp_path / "twice.mcap"
    rec = Recorder(path, scenario_text="", run={})
    rec.pose(0.0, "wet0", 1.0, 1.0, 0.0)
    rec.close()
    size = path.stat().st_size
    rec.close()
    assert rec.closed and path.stat().st_size == size
    with pytest.raises(ValueError, match="closed"):
        rec.pose(0.1, "wet0", 1.0, 1.0, 0.0)

    path = tmp_path / "boom.mcap"
    with pytest.raises(RuntimeError, match="boom"), Recorder(path, scenario_text="s", run={"name": "boom"}) as rec:
        rec.pose(0.0, "wet0", 1.0, 1.0, math.pi / 2)
        raise RuntimeError("boom")
    log = read_log(path)
    assert not log.truncated
    assert log.poses("wet0")[0, 3] == pytest.approx(math.pi / 2)
    with open(path, "rb") as f:
        assert len(list(make_reader(f).iter_messages())) == 1


def test_bad_arguments(tmp_path):
    with Recorder(tmp_path / "bad.mcap", scenario_text="", run={}) as rec:
        with pytest.raises(ValueError, match="round event"):
            rec.round_event(0.0, 1, "teleport", None, "")
        with pytest.raises(ValueError, match="log level"):
            rec.event(0.0, "LOUD", "x")
        with pytest.raises(ValueError, match="negative"):
            rec.pose(-1.0, "wet0", 0.0, 0.0, 0.0)
    assert isinstance(read_log(tmp_path / "bad.mcap"), Log)


# -- the recorder in a process of its own ------------------------------------------------------------


def messages(path):
    with open(path, "rb") as f:
        return [(c.topic, s.name, m.log_time, m.publish_time, m.data)
                for s, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_piped_recorder_writes_the_same_log(tmp_path, real_plan):
    write_every_topic(tmp_path / "here.mcap", real_plan)
    write_every_topic(tmp_path / "piped.mcap", real_plan, recorder=PipedRecorder)
    here, piped = read_log(tmp_path / "here.mcap"), read_log(tmp_path / "piped.mcap")
    assert not piped.truncated
    assert piped.scenario_text == here.scenario_text and piped.run == here.run
    assert messages(tmp_path / "piped.mcap") == messages(tmp_path / "here.mcap")


PIPED_CHILD = textwrap.dedent("""
    import sys, time
    from testbed.log.recorder_process import PipedRecorder
    rec = PipedRecorder(sys.argv[1], scenario_text="name = 'crash'", run={"name": "crash"})
    print("recorder", rec.pid, flush=True)
    for k in range(3000):  # 100 simulated seconds at 30 Hz: it is killed long before the end
        rec.pose(k / 30, "wet0", 0.01 * k, 1.0, 0.0)
        print(k, flush=True)
        time.sleep(0.002)
    time.sleep(60)
""")


def start_piped_child(path, after=80):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", PIPED_CHILD, str(path)], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, text=True)
    recorder_pid = int(child.stdout.readline().split()[1])
    for line in child.stdout:
        if int(line) >= after:  # 80: 2.67 s simulated, several batches sent
            return child, recorder_pid
    raise AssertionError("the child stopped writing")


def gone(pid, within_s):
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                return True
        except OSError:
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("after", [80, 16])
def test_sigkill_of_the_writer_leaves_a_complete_log(tmp_path, after):
    # 16 poses in, the recorder process has most likely not finished starting: its death signal
    # waits, blocked, until it can finish the log.
    path = tmp_path / "parent-killed.mcap"
    child, recorder_pid = start_piped_child(path, after)
    child.send_signal(signal.SIGKILL)
    child.wait()
    # The recorder sees its input end (or its death signal), finishes the log and exits.
    assert gone(recorder_pid, within_s=2.0)
    log = read_log(path)
    assert not log.truncated
    times = [t for t, _ in log.topic("/truth/wet0/pose")]
    # Everything sent before the kill, in batches of half a simulated second, is there.
    assert len(times) >= after - 15 and times == pytest.approx([k / 30 for k in range(len(times))])


def flushed_poses(path):
    """How many poses a log being written holds so far (0 while it is not yet readable)."""
    try:
        return len(read_log(path).topic("/truth/wet0/pose"))
    except LogError:
        return 0


def test_a_killed_recorder_is_a_clear_error_and_its_log_stays_readable(tmp_path):
    path = tmp_path / "recorder-killed.mcap"
    rec = PipedRecorder(path, scenario_text="s", run={"name": "r"})
    try:
        for k in range(90):
            rec.pose(k / 30, "wet0", 0.0, 0.0, 0.0)
        # The batches so far are written and flushed; the child may still be starting (its imports
        # take a good part of a second on a loaded machine), so wait for them rather than a fixed time.
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (path.exists() and flushed_poses(path) >= 30):
            time.sleep(0.05)
        os.kill(rec.pid, signal.SIGKILL)
        with pytest.raises(RecorderDiedError, match=rf"recorder process \(pid {rec.pid}\)"):
            for k in range(90, 3000):
                rec.pose(k / 30, "wet0", 0.0, 0.0, 0.0)
    finally:
        rec.close()
    log = read_log(path)
    assert log.truncated and len(log.topic("/truth/wet0/pose")) >= 30
