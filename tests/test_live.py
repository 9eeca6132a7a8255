"""The live view: `wetbed run --live` serves the running round over Foxglove's WebSocket protocol, in both
modes; a real WebSocket client subscribes, and decodes poses and the scene while the round runs."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import small_scenario, wetbed
from websockets.sync.client import connect

from testbed.config.scenario import to_toml
from testbed.log.recorder import schema_bytes

pytestmark = pytest.mark.e2e
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # the server's binary opcode for a message on a subscription
# Centralized unpaced runs the test's round at about 19 x real time; paced at 4 it lasts about 12 s,
# room for a client on a loaded machine to connect and subscribe while it runs.
SPEED = {"centralized": 4.0, "distributed": 10.0}


def watch(url: str, topics: tuple[str, ...], poses: int, timeout_s: float = 120.0) -> dict[str, list[dict]]:
    """Subscribe to `topics` (and every /truth/*/pose) and collect decoded messages by topic until `poses`
    poses and one message of each topic arrived."""
    got: dict[str, list[dict]] = {}
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=30) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[int, dict] = {}
        subscriptions: dict[int, str] = {}
        while sum(len(v) for k, v in got.items() if k.endswith("/pose")) < poses or \
                not all(t in got for t in topics):
            frame = ws.recv(timeout=timeout_s)
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["topic"] in topics or re.fullmatch(r"/truth/\w+/pose", c["topic"])]
                    for c in new:
                        channels[c["id"]] = c
                        subscriptions[len(subscriptions) + 1] = c["topic"]
                    if new:
                        first = len(subscriptions) - len(new) + 1
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": first + i, "channelId": c["id"]} for i, c in enumerate(new)]}))
                continue
            if frame[0] == MESSAGE_DATA:
                sub = int.from_bytes(frame[1:5], "little")
                got.setdefault(subscriptions[sub], []).append(json.loads(frame[13:]))
        schemas = {c["topic"]: c for c in channels.values()}
    got["__channels__"] = list(schemas.values())
    return got


def _live_round(tmp_path: Path, mode: str) -> tuple[dict[str, list[dict]], subprocess.CompletedProcess]:
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(small_scenario("live", noncooperative=1)))
    run = subprocess.Popen([sys.executable, "-m", "testbed", "run", str(scenario), "--mode", mode,
                            "--live", "127.0.0.1:0", "--log", str(tmp_path / "run.mcap"),
                            "--report", str(tmp_path / "report.json"), "--speed", str(SPEED[mode])],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: list[str] = []
    try:
        assert run.stderr is not None
        for line in run.stderr:
            lines.append(line)
            if found := re.search(r"live view: (ws://\S+)", line):
                break
        else:
            raise AssertionError(f"no live view announced: {''.join(lines)}")
        rest: list[str] = []
        drain = threading.Thread(target=lambda: rest.extend(run.stderr), daemon=True)  # type: ignore[arg-type]
        drain.start()
        got = watch(found.group(1), ("/scene", "/harvesters/energy"), poses=20)
        out, _ = run.communicate(timeout=300)
        drain.join(10)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    return got, subprocess.CompletedProcess(run.args, run.returncode, out, "".join(lines + rest))


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_a_client_decodes_poses_and_the_scene_while_the_round_runs(tmp_path, mode, no_leftover_processes):
    got, done = _live_round(tmp_path, mode)
    assert done.returncode == 0, done.stderr
    poses = got.get("/truth/wet0/pose", [])
    assert poses, sorted(got)
    for pose in poses:  # foxglove.PoseInFrame as the log holds it
        assert pose["frame_id"] == "world" and 0 <= pose["pose"]["position"]["x"] <= 5
    assert len({(p["pose"]["position"]["x"], p["pose"]["position"]["y"]) for p in poses}) > 1  # it moves
    assert got["/scene"][0]["entities"]  # the floor, sent again to a client that subscribes late
    assert len(got["/harvesters/energy"][0]["energy_j"]) == 4
    channels = {c["topic"]: c for c in got["__channels__"]}
    assert channels["/truth/wet0/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert channels["/truth/wet0/pose"]["encoding"] == "json"
    for topic, name in (("/scene", "foxglove.SceneUpdate"), ("/truth/wet0/pose", "foxglove.PoseInFrame")):
        assert channels[topic]["schemaEncoding"] == "jsonschema"  # the log's own schema, as the log has it
        assert json.loads(channels[topic]["schema"]) == json.loads(schema_bytes(name))
    report = json.loads((tmp_path / "report.json").read_text())["rounds"][0]
    assert report["completed"] and all(report["satisfied"])
    # Paced to be watched in both modes (centralized runs about 15 times real time unpaced here).
    assert 0 < report["realtime_factor"] <= SPEED[mode] * 1.05


def test_a_taken_port_is_bad_input_before_anything_starts(tmp_path):
    import socket

    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(small_scenario("live", noncooperative=1)))
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = wetbed("run", scenario, "--mode", "centralized", "--live", f"127.0.0.1:{port}",
                      "--log", tmp_path / "run.mcap")
    assert done.returncode == 2, done.stderr
    assert "--live" in done.stderr and "the port is taken" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "run.mcap").exists()
    bad = wetbed("run", scenario, "--mode", "centralized", "--live", "nowhere", "--log", tmp_path / "run.mcap")
    assert bad.returncode == 2 and "expected HOST:PORT" in bad.stderr
