"""The typed messages: each a JSON round trip, valid against its schema, fields in the log's order;
the envelope's wire format."""

import json

import jsonschema
import pytest

from testbed.log.messages import (
    AGENT_EVENT_SCHEMA,
    LOGGED,
    PROXIMITY_SCHEMA,
    AgentEventMessage,
    CmdVel,
    Collisions,
    Envelope,
    Estimate,
    HarvesterEnergy,
    HarvesterPower,
    HarvesterReport,
    ProcessEntry,
    Proximity,
    RoundEvent,
    RoundSummary,
    UwbFix,
)
from testbed.log.recorder import SCHEMA_FILES, schema

EXAMPLES = [
    UwbFix(12.5, 1.25, -0.5, False),
    UwbFix(12.5, 1.25, -0.5, True, yaw_rad=-3.0),
    Estimate(3.0, 1.0, 2.0, 0.1, -0.2, 0.3, ((0.01, 0.001), (0.001, 0.02))),
    CmdVel(4.5, 0.2, -1.5),
    AgentEventMessage("arrive", None, "", 7.25),
    AgentEventMessage("dwell_start", 2, "beam 1", 8.0),
    Proximity(8.0, ((0.25, -0.05), (-0.1, 0.2))),
    Proximity(8.1, ()),
    HarvesterEnergy((0.0, 0.5, 1e-3)),
    HarvesterEnergy(()),
    HarvesterPower((8.2e-3, 0.0), (3.9e-3, 0.0)),
    HarvesterPower((8.2e-3, 0.0), (3.9e-3, 0.0), (True, False)),
    HarvesterReport(3, 0.0195, 41.25),
    RoundEvent(1, "start", None, "scenario x, seed 3"),
    RoundEvent(2, "dwell_end", 0, "beam 1"),
    RoundSummary(1, False, None, Collisions(0, 0), 0.3, (0.02, 0.02), 0.0, 0.0015),
    RoundSummary(3, True, "nc1 lost", Collisions(1, 4), 0.2, (0.02,), 28.5, 2.8,
                 (ProcessEntry("orchestrator", 10), ProcessEntry("physics", 11))),
    RoundSummary(1, True, None, Collisions(0, 0), 0.3, (0.02,), 90.0, 9.0, (), 2),
]


def schema_of(cls):
    wire_only = {AgentEventMessage: AGENT_EVENT_SCHEMA, Proximity: PROXIMITY_SCHEMA}
    return wire_only[cls] if cls in wire_only else schema(cls.SCHEMA)


def test_every_schema_has_a_class():
    wetbed = {name for name in SCHEMA_FILES if name.startswith("wetbed.") and not name.startswith("wetbed.plan")}
    assert {cls.SCHEMA for cls in LOGGED} == wetbed
    assert {type(m) for m in EXAMPLES} == {*LOGGED, AgentEventMessage, Proximity}
    jsonschema.Draft202012Validator.check_schema(AGENT_EVENT_SCHEMA)
    jsonschema.Draft202012Validator.check_schema(PROXIMITY_SCHEMA)


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_a_message_is_a_json_round_trip_valid_against_its_schema(msg):
    cls = type(msg)
    data = msg.to_json()
    assert cls.from_json(data) == msg
    wire = json.loads(json.dumps(data))  # as the log and the bus carry it
    assert wire == data and cls.from_json(wire) == msg
    hash(msg)  # frozen all the way down
    jsonschema.Draft202012Validator(schema_of(cls)).validate(data)
    # The schema's fields, in its order: the log's bytes stay what they were.
    assert list(data)[:len(schema_of(cls)["required"])] == schema_of(cls)["required"]


def test_the_log_fix_has_no_compass_heading_and_the_wire_fix_has_one():
    assert "yaw_rad" not in UwbFix(1.0, 2.0, 3.0, False).to_json()
    assert UwbFix(1.0, 2.0, 3.0, False, 0.5).to_json()["yaw_rad"] == 0.5


@pytest.mark.parametrize("msg", [EXAMPLES[1], EXAMPLES[2], EXAMPLES[3]], ids=lambda m: type(m).__name__)
def test_the_envelope_carries_the_networks_bookkeeping_beside_the_payload(msg):
    envelope = Envelope(msg, sent_sim_s=10.0, latency_s=0.011, lost=isinstance(msg, CmdVel))
    data = json.loads(json.dumps(envelope.to_json()))
    assert data == {"sent_sim_s": 10.0, "latency_s": 0.011, "lost": isinstance(msg, CmdVel), "msg": msg.to_json()}
    assert Envelope.from_json(data, type(msg)) == envelope
    assert envelope.arrive_s == pytest.approx(10.011)
    assert Envelope(msg, 1.0, 0.0).lost is False


def test_from_json_keeps_the_old_tolerance_for_a_missing_detail():
    assert RoundEvent.from_json({"round": 1, "event": "end", "stop": None}).detail == ""
    assert AgentEventMessage.from_json({"kind": "arrive", "stop": 0, "stamp_local_s": 1.0}).detail == ""
