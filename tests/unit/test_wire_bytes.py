"""Pinned wire bytes: every message type encodes to exactly the bytes the codec wrote before."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.messages import (
    Abort,
    Configure,
    DecodeError,
    Event,
    Grant,
    Hello,
    JointCommand,
    JointState,
    Matrix,
    NamedVector,
    Pace,
    Prediction,
    Probe,
    Status,
    StepDone,
    StepLags,
    Wrench,
    array,
    decode,
    encode,
)

# Generated once from the hand-written codec (before the field-table refactor) with
# `python tests/unit/test_wire_bytes.py --write`; never regenerate it to make a test pass.
GOLDEN = Path(__file__).resolve().parent.parent / "data" / "wire_bytes.json"

NAN_PAYLOADS = np.array(
    [0x7FF8000000000001, 0x7FF0000000000001, 0xFFF8DEADBEEF0001], dtype=np.uint64
).view(np.float64)
SPECIAL = array([math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308])
LONG = array(np.linspace(-1.0, 1.0, 40))  # 320 bytes: ext 16 instead of fixext / ext 8


def js(n: int, scale: float = 1.0) -> JointState:
    base = np.arange(n, dtype=np.float64) * scale
    return JointState(array(base), array(-base), array(base + 0.5), array([0.1, -0.0, 1e-300]))


# (id, body, header, expected): expected None means "decodes to an equal body", a payload
# object is the normalised body that decode gives back, a str is the DecodeError text.
CASES: list[tuple[str, object, dict, object]] = [
    ("js_n1", js(1), {}, None),
    ("js_n2", js(2, 0.25), {"port": "state", "k": 0}, None),
    ("js_n7_big", js(7, 1e300), {"k": 2**63 - 1}, None),
    ("js_long", JointState(LONG, LONG, LONG, array([1, 2, 3])), {}, None),
    (
        "js_from_lists",
        JointState([1, 2], (3.0, 4.0), np.array([5, 6], dtype=np.float32), [[7.0, 8.0, 9.0]]),
        {},
        JointState(array([1, 2]), array([3, 4]), array([5, 6]), array([7, 8, 9])),
    ),
    ("js_empty", JointState(array([]), array([]), array([]), array([0, 0, 0])), {},
     "body.q: expected length >= 1, got 0"),
    ("js_nan", JointState(array([0, math.nan]), array([0, 0]), array([0, 0]),
                          array([0, 0, 0])), {},
     "body.q: expected finite values, got np.float64(nan) at index 1"),
    ("js_ragged", JointState(array([1, 2]), array([1]), array([1, 2]), array([0, 0, 0])), {},
     "body.dq: expected length 2 (same as q), got 1"),
    ("jc_torque", JointCommand("torque", array([1.0, -2.0])), {"port": "command", "k": 5}, None),
    ("jc_voltage", JointCommand("voltage", array([12.0])), {"k": -1}, None),
    ("jc_special", JointCommand("torque", SPECIAL), {}, None),
    ("jc_nan_payloads", JointCommand("voltage", array(NAN_PAYLOADS)), {}, None),
    ("jc_bad_mode", JointCommand("position", array([1.0])), {},
     "body.mode: expected 'torque' or 'voltage', got str 'position'"),
    ("jc_empty_u", JointCommand("torque", array([])), {}, "body.u: expected length >= 1, got 0"),
    ("wrench", Wrench("ee", array([1, 2, 3]), array([0, 0, -0.0])), {}, None),
    ("wrench_unicode", Wrench("Handgelenk ✋ 手首", array([0.5] * 3), array([1e-310] * 3)), {},
     None),
    ("wrench_empty_site", Wrench("", array([0] * 3), array([0] * 3)), {},
     "body.site: expected non-empty str, got ''"),
    ("nv_empty", NamedVector((), array([])), {}, None),
    ("nv_input_record", NamedVector(("source_step", "age", "rejected"),
                                    array([-1.0, math.nan, 0.0])), {}, None),
    ("nv_unicode_special", NamedVector(tuple(f"ä{i}🙂" for i in range(6)), SPECIAL), {}, None),
    ("nv_list_names", NamedVector(["a", "b"], array([1, 2])), {},
     NamedVector(("a", "b"), array([1, 2]))),
    ("nv_duplicate", NamedVector(("a", "a"), array([1, 2])), {},
     "body.names[1]: expected unique names, 'a' repeats"),
    ("matrix_0x3", Matrix(0, 3, array([])), {}, None),
    ("matrix_2x2", Matrix(2, 2, array([1, 2, 3, 4])), {}, None),
    ("matrix_np_ints", Matrix(np.int64(1), np.int32(2), array([1, 2])), {},
     Matrix(1, 2, array([1, 2]))),
    ("matrix_short", Matrix(3, 2, array([1, 2])), {},
     "body.values: expected length 6 (rows x cols), got 2"),
    ("prediction_0", Prediction(0, 1, array([]), array([])), {}, None),
    ("prediction_3x2", Prediction(3, 2, array(np.arange(6)), array(np.ones(6) * 0.1)), {}, None),
    ("hello", Hello("plant", 4242, "host-1", True, {"numpy": "2.1", "cosim": "0.1.0"}), {},
     None),
    ("hello_empty", Hello("", 0, "", False, {}), {"port": ""}, None),
    ("hello_unicode", Hello("Ünïcode", np.int64(7), "höst", np.bool_(False), {"ключ": "值"}),
     {"run": "лаб-1", "src": "🤖"}, Hello("Ünïcode", 7, "höst", False, {"ключ": "值"})),
    ("configure", Configure("run-1", "plant", 'name = "x"\ndt = 0.001\n'), {}, None),
    ("configure_long", Configure("r", "p", "# " + "é" * 300 + "\n"), {}, None),
    ("grant_0", Grant(0), {"src": "orchestrator"}, None),
    ("grant_max", Grant(2**63 - 1), {}, None),
    ("grant_negative", Grant(-1), {}, "body.until: expected int >= 0, got -1"),
    (
        "step_done",
        StepDone("plant", 41, False, (("plant.state", 40, b"\x00\xff"), ("c", -1, b"")),
                 {"rtf": 1.5, "wall": 0.0}),
        {},
        None,
    ),
    ("step_done_none", StepDone("p", -1, True, (), {}), {}, None),
    (
        "step_done_coerced",
        StepDone("p", np.int64(3), np.bool_(True), [("c", np.int32(1), bytearray(b"x"))],
                 {"n": 2, "m": np.float32(0.5)}),
        {},
        StepDone("p", 3, True, (("c", 1, b"x"),), {"n": 2.0, "m": 0.5}),
    ),
    ("step_done_inf_stat", StepDone("p", 0, True, (), {"x": math.inf}), {},
     "body.stats['x']: expected finite float, got inf"),
    ("abort", Abort("controller died: ✗", "orchestrator", -(2**63)), {}, None),
    ("status", Status("plant", 10, 9, "waiting", "controller.command@9"), {}, None),
    ("status_start", Status("p", -1, -1, "starting", ""), {}, None),
    ("probe_0", Probe(0), {"port": "state", "k": -1}, None),
    ("probe_max", Probe(2**64 - 1), {}, None),
    ("event", Event(2, "plant", "plant.link2.mass = 4.5 ✓"), {"port": "events", "k": 1500},
     None),
    # added with real time's self-pacing (pinned when the types were introduced)
    ("step_lags", StepLags("plant", 8, array([-0.0005, 0.0, 0.0123, -0.0])), {}, None),
    ("step_lags_none", StepLags("p", 0, array([])), {}, None),
    ("step_lags_inf", StepLags("p", 0, array([math.inf])), {},
     "body.lags: expected finite values, got np.float64(inf) at index 0"),
    ("pace", Pace(1_766_620_000_123_456), {"src": "orchestrator"}, None),
    ("pace_negative", Pace(-1), {}, "body.start_us: expected int >= 0, got -1"),
]


def wire(body: object, header: dict) -> bytes:
    return encode(body, run=header.get("run", "run-1"), src=header.get("src", "plant"),
                  port=header.get("port", "p"), k=header.get("k", 3))


def golden() -> dict[str, str]:
    return json.loads(GOLDEN.read_text())


def test_every_case_is_pinned_and_every_type_is_covered() -> None:
    assert [case[0] for case in CASES] == list(golden())
    from cosim.messages import PAYLOAD_TYPES

    assert {type(case[1]).__name__ for case in CASES} == set(PAYLOAD_TYPES)


@pytest.mark.parametrize(("body", "header"), [c[1:3] for c in CASES], ids=[c[0] for c in CASES])
def test_bytes_are_unchanged(request: pytest.FixtureRequest, body: object, header: dict) -> None:
    case_id = request.node.callspec.id
    assert wire(body, header).hex() == golden()[case_id]


@pytest.mark.parametrize(("body", "header", "expected"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_pinned_bytes_decode(request: pytest.FixtureRequest, body: object, header: dict,
                             expected: object) -> None:
    data = bytes.fromhex(golden()[request.node.callspec.id])
    if isinstance(expected, str):
        with pytest.raises(DecodeError) as info:
            decode(data)
        assert str(info.value) == expected
        assert info.value.header["k"] == header.get("k", 3)
        return
    env = decode(data)
    assert env.body == (body if expected is None else expected)
    assert (env.run, env.src, env.port, env.k) == (
        header.get("run", "run-1"), header.get("src", "plant"), header.get("port", "p"),
        header.get("k", 3))


if __name__ == "__main__" and "--write" in sys.argv:
    if GOLDEN.exists():
        sys.exit(f"{GOLDEN} exists; it pins the old codec's bytes and must not be rewritten")
    GOLDEN.write_text(json.dumps({c[0]: wire(c[1], c[2]).hex() for c in CASES}, indent=1) + "\n")
