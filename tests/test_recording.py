"""Recordings: MCAP with JSON messages that round-trip float64 and validate against their schema."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
from mcap.reader import make_reader

import messages
from orchestrator.recording import RecordingWriter, load_recording


def test_recording_round_trips_values_bit_exactly_with_steps_and_sim_time(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.002, metadata={"run_id": "r"})
    states = []
    for k in range(50):
        state = messages.JointState(rng.normal(size=2), rng.normal(size=2) * 1e-300,
                                    rng.normal(size=2) * 1e300, rng.normal(size=3))
        states.append(state)
        writer.add("plant.state", k, state)
    writer.add("plant.status", 3, messages.NamedVector(("a", "b"), np.array([np.nan, 1.0])))
    writer.close()
    channels = load_recording(path)
    assert list(channels["plant.state"].k) == list(range(50))
    q = channels["plant.state"]["q"]
    assert q.tobytes() == np.array([s.q for s in states]).tobytes()
    assert channels["plant.state"]["tau"].tobytes() == np.array([s.tau for s in states]).tobytes()
    status = channels["plant.status"]
    assert np.isnan(status["values"][0][0]) and status["values"][0][1] == 1.0
    assert status["names"] == [["a", "b"]]
    with open(path, "rb") as stream:
        for _schema, _channel, message in make_reader(stream).iter_messages():
            if message.sequence == 10 and _channel.topic == "plant.state":
                assert message.log_time == round(10 * 0.002 * 1e9)


def test_every_recorded_message_validates_against_its_channel_schema(tmp_path):
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.001)
    writer.add("c.command", 0, messages.JointCommand("torque", np.array([1.0, -2.0])))
    writer.add("p.state", 0, messages.JointState(np.zeros(2), np.ones(2), np.zeros(2),
                                                 np.array([0.1, 0.0, 0.2])))
    writer.add("h.wrench", 0, messages.Wrench("ee", np.array([1.0, 2.0, 3.0]), np.zeros(3)))
    writer.close()
    with open(path, "rb") as stream:
        seen = 0
        for schema, channel, message in make_reader(stream).iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            seen += 1
    assert seen == 3
