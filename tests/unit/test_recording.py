"""Recordings: MCAP with JSON messages that round-trip float64 and validate against their schema."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from cosim import messages
from cosim.messages.recording import RecordingWriter, load_recording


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


def test_every_message_of_a_real_run_validates_against_its_channel_schema(tmp_path):
    # The quickstart for 300 steps, in-process: input records carry NaN ages at step 0, which
    # the recorder writes as null, so the float-array schemas must allow null.
    from cosim.orchestrator.config import load_experiment
    from cosim.orchestrator.run import execute

    root = Path(__file__).resolve().parents[2]
    exp = load_experiment(root / "experiments" / "quickstart.toml",
                          overrides=["duration=0.3", "recording.plot=false"])
    code, folder, summary = execute(exp, tmp_path / "run", in_process=True, quiet=True)
    assert code == 0, summary.get("reason")
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    seen, nulls, topics = 0, 0, set()
    with open(folder.recording, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[schema.id].validate(json.loads(message.data))
            nulls += b"null" in message.data
            topics.add(channel.topic)
            seen += 1
    assert seen >= 300 * 3 and len(topics) >= 3
    assert nulls, "no non-finite value was recorded, so the null case went untested"


def test_named_vector_channels_read_as_named_columns_beside_values_and_names(tmp_path):
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.001)
    for k in range(4):
        writer.add("controller.in.state", k, messages.NamedVector(
            ("source_step", "age", "rejected"), np.array([k - 1.0, 1.0 + k, 0.0])))
    writer.close()
    seen = load_recording(path)["controller.in.state"]
    assert seen["age"].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert seen["source_step"].tolist() == [-1.0, 0.0, 1.0, 2.0]
    assert list(seen.columns) == ["source_step", "age", "rejected"]
    assert seen["values"].shape == (4, 3)
    assert seen["names"][0] == ["source_step", "age", "rejected"]
    assert "age" in seen and "speed" not in seen


def test_named_vector_whose_names_change_has_no_columns(tmp_path):
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.001)
    writer.add("x.status", 0, messages.NamedVector(("a",), np.array([1.0])))
    writer.add("x.status", 1, messages.NamedVector(("b",), np.array([2.0])))
    writer.close()
    status = load_recording(path)["x.status"]
    assert status.columns == {}
    with pytest.raises(KeyError, match="names, values"):
        status["a"]


def test_chunked_reading_gives_the_same_channels_as_one_pass_and_as_mcaps_reader(tmp_path,
                                                                         monkeypatch):
    from cosim.messages import recording

    rng = np.random.default_rng(3)
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.001)
    # written out of step order, with a step written twice, on three kinds of channel
    for k in [*range(40, 100), *range(0, 40), 57]:
        writer.add("plant.state", k, messages.JointState(rng.normal(size=2), rng.normal(size=2),
                                                         rng.normal(size=2), rng.normal(size=3)))
        writer.add("c.diagnostics", k, messages.NamedVector(("a", "b"), rng.normal(size=2)))
        writer.add("c.command", k, messages.JointCommand("torque", rng.normal(size=2)))
    writer.close()
    monkeypatch.setattr(recording, "_CHUNK_ROWS", 1 << 30)
    whole = load_recording(path)
    monkeypatch.setattr(recording, "_CHUNK_ROWS", 7)
    read = load_recording(path)
    assert read.keys() == whole.keys()
    for name, channel in whole.items():
        np.testing.assert_array_equal(read[name].k, channel.k)
        for field, column in channel.fields.items():
            if isinstance(column, np.ndarray):
                assert read[name].fields[field].dtype == column.dtype
                np.testing.assert_array_equal(read[name].fields[field], column)
            else:
                assert read[name].fields[field] == column
    # the same rows as mcap's own reader in log-time order, sorted stably by step
    with open(path, "rb") as stream:
        rows = [json.loads(message.data) for _s, channel, message
                in make_reader(stream).iter_messages(log_time_order=True)
                if channel.topic == "plant.state"]
    rows.sort(key=lambda row: row["k"])
    np.testing.assert_array_equal(whole["plant.state"].fields["q"], [row["q"] for row in rows])
    assert list(whole["plant.state"].k[55:60]) == [55, 56, 57, 57, 58]


def _joined_windows(windows):
    out = {}
    for window in windows:
        for name, channel in window.items():
            out.setdefault(name, []).append(channel)
    return out


def test_windows_of_a_recording_joined_are_the_whole_recording(tmp_path, monkeypatch):
    """Records out of step order across chunks (as a distributed run writes them: each
    participant's batch as it arrives) and events appended at the end, with steps from the
    start: every window holds whole steps, in order, and the windows joined are
    load_recording's channels."""
    from cosim.messages import mcapfile, recording
    from cosim.messages.recording import joined_channels, read_windows

    monkeypatch.setattr(recording, "CHUNK_BYTES", 4096)  # many small chunks
    rng = np.random.default_rng(3)
    path = tmp_path / "recording.mcap"
    writer = RecordingWriter(path, dt=0.001)
    for start in range(0, 3000, 64):  # the plant's batch, then the controller's, lagging
        for k in range(start, start + 64):
            writer.add("plant.state", k, messages.JointState(
                rng.normal(size=2), rng.normal(size=2), rng.normal(size=2), rng.normal(size=3)))
        for k in range(max(0, start - 40), start + 24):
            writer.add("controller.status", k, messages.NamedVector(
                ("a", "b"), np.array([float(k), np.nan if k % 7 == 0 else 1.0])))
    for k in range(2976, 3000):
        writer.add("controller.status", k, messages.NamedVector(("a", "b"),
                                                                np.array([float(k), 1.0])))
    for k in (5, 5, 1800):
        writer.add("events", k, messages.Event(0, "controller", f"at {k}"))
    writer.close()
    with open(path, "rb") as stream:
        assert mcapfile.read_summary(stream).statistics.chunk_count > 20
    whole = load_recording(path)
    windows = list(read_windows(path, window_records=500))
    assert len(windows) > 10
    spans = [(min(int(c.k.min()) for c in w.values()), max(int(c.k.max()) for c in w.values()))
             for w in windows]
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:], strict=False))  # whole steps
    joined = _joined_windows(windows)
    assert sorted(joined) == sorted(whole)
    for name, channel in whole.items():
        together = joined_channels(joined[name])
        np.testing.assert_array_equal(together.k, channel.k)
        for field, column in channel.fields.items():
            if isinstance(column, np.ndarray):
                np.testing.assert_array_equal(together[field], column)
            else:
                assert together[field] == column
        for column in channel.columns:
            np.testing.assert_array_equal(together[column], channel[column])


def test_a_recording_without_a_summary_is_one_window(tmp_path):
    from mcap.writer import Writer

    from cosim.messages.recording import read_windows

    path = tmp_path / "plain.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, use_summary_offsets=False, use_chunking=False,
                        repeat_channels=False, repeat_schemas=False, use_statistics=False)
        writer.start()
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channel = writer.register_channel("x", "json", schema, metadata={"type": "NamedVector"})
        for k in range(3):
            writer.add_message(channel, k, json.dumps(
                {"k": k, "names": ["a"], "values": [k]}).encode(), k)
        writer.finish()
    (window,) = read_windows(path)
    assert window["x"].k.tolist() == [0, 1, 2]


@pytest.mark.parametrize("sample", [
    dict(source_step=-1, age=None),                     # nothing visible yet: age NaN -> null
    dict(source_step=0, age=0),
    dict(source_step=123_456_789, age=3, rejected="bad frame"),
    dict(source_step=2**53 + 2, age=2**40),             # steps past float64's integers
])
def test_input_record_json_is_the_json_writers_bytes_of_input_record(sample):
    from cosim.services.runtime.inputs import input_record, input_record_json
    from cosim.services.runtime.participant import InputSample

    seen = InputSample(value=None, **sample)
    for k in (0, 7, 2**31 + 5):
        assert input_record_json(seen, k) == messages.to_json_bytes(input_record(seen), k)


def test_records_added_as_json_read_back_as_the_same_channel(tmp_path):
    from cosim.services.runtime.inputs import input_record, input_record_json
    from cosim.services.runtime.participant import InputSample

    samples = [InputSample(value=None, source_step=k - 1, age=1 if k else None)
               for k in range(5)]
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    writer = RecordingWriter(a, dt=0.001)
    writer.add_many(("c.in.state", k, input_record(s)) for k, s in enumerate(samples))
    writer.close()
    writer = RecordingWriter(b, dt=0.001)
    writer.add_json_many(messages.NamedVector, (("c.in.state", k, input_record_json(s, k))
                                                for k, s in enumerate(samples)))
    writer.close()
    assert writer.count == 5
    assert a.read_bytes() == b.read_bytes()
