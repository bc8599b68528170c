"""Tests for messages: round trips, schema versions, validation rules, fuzzing and JSON views."""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import pickle
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim import messages
from cosim.messages import (
    MIN_SCHEMA_VERSION,
    PAYLOAD_TYPES,
    SCHEMA_VERSION,
    Abort,
    Configure,
    DecodeError,
    Envelope,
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
    decode_as,
    encode,
    json_schema,
    to_json_bytes,
    to_jsonable,
)

# deadline=None: timing of the first examples includes numpy/msgpack warm-up on a shared box
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ---- strategies -------------------------------------------------------------------------------

# Bit patterns that float strategies rarely or never produce: NaN payloads (quiet, signalling,
# negative), -0.0, infinities, the smallest and largest subnormals.
SPECIAL_BITS = [
    0x7FF8000000000001,
    0x7FF0000000000001,
    0xFFF8DEADBEEF0001,
    0x8000000000000000,
    0x7FF0000000000000,
    0xFFF0000000000000,
    0x0000000000000001,
    0x000FFFFFFFFFFFFF,
]
any_bits = st.one_of(st.sampled_from(SPECIAL_BITS), st.integers(0, 2**64 - 1))
finite_floats = st.floats(allow_nan=False, allow_infinity=False)  # includes -0.0, subnormals
text = st.text(max_size=12)  # default alphabet: any unicode except surrogates
name_text = st.text(min_size=1, max_size=12)


def any_array(min_size: int = 0, max_size: int = 8) -> st.SearchStrategy[np.ndarray]:
    """Arrays of arbitrary float64 bit patterns (NaN payloads survive: built from uint64)."""
    return st.lists(any_bits, min_size=min_size, max_size=max_size).map(
        lambda bits: array(np.array(bits, dtype=np.uint64).view(np.float64))
    )


def finite_array(min_size: int = 0, max_size: int = 8) -> st.SearchStrategy[np.ndarray]:
    return st.lists(finite_floats, min_size=min_size, max_size=max_size).map(array)


@st.composite
def joint_states(draw: st.DrawFn) -> JointState:
    n = draw(st.integers(1, 8))
    return JointState(
        draw(finite_array(n, n)),
        draw(finite_array(n, n)),
        draw(finite_array(n, n)),
        draw(finite_array(3, 3)),
    )


@st.composite
def named_vectors(draw: st.DrawFn) -> NamedVector:
    names = tuple(draw(st.lists(name_text, unique=True, max_size=8)))
    values = draw(any_array(len(names), len(names)))
    return NamedVector(names, values)


@st.composite
def matrices(draw: st.DrawFn) -> Matrix:
    rows, cols = draw(st.integers(0, 4)), draw(st.integers(1, 4))
    return Matrix(rows, cols, draw(finite_array(rows * cols, rows * cols)))


@st.composite
def predictions(draw: st.DrawFn) -> Prediction:
    rows, outputs = draw(st.integers(0, 4)), draw(st.integers(1, 3))
    n = rows * outputs
    return Prediction(rows, outputs, draw(finite_array(n, n)), draw(finite_array(n, n)))


MESSAGES: dict[type, st.SearchStrategy] = {
    JointState: joint_states(),
    JointCommand: st.builds(JointCommand, st.sampled_from(["torque", "voltage"]), any_array(1, 8)),
    Wrench: st.builds(Wrench, name_text, finite_array(3, 3), finite_array(3, 3)),
    NamedVector: named_vectors(),
    Matrix: matrices(),
    Prediction: predictions(),
    Hello: st.builds(
        Hello,
        text,
        st.integers(0, 2**31),
        text,
        st.booleans(),
        st.dictionaries(text, text, max_size=4),
    ),
    Configure: st.builds(Configure, text, text, st.text(max_size=200)),
    Grant: st.builds(Grant, st.integers(0, 2**63 - 1)),
    StepDone: st.builds(
        StepDone,
        text,
        st.integers(-1, 2**40),
        st.booleans(),
        st.lists(st.tuples(text, st.integers(-1, 2**40), st.binary(max_size=40)), max_size=4).map(
            tuple
        ),
        st.dictionaries(text, finite_floats, max_size=4),
    ),
    Abort: st.builds(Abort, text, text, st.integers(-(2**63), 2**63 - 1)),
    Status: st.builds(Status, text, st.integers(-1, 2**40), st.integers(-1, 2**40), text, text),
    Probe: st.builds(Probe, st.integers(0, 2**64 - 1)),
    Event: st.builds(Event, st.integers(0, 2**40), text.filter(bool), text),
    StepLags: st.builds(StepLags, text, st.integers(0, 2**40), finite_array(0, 16)),
    Pace: st.builds(Pace, st.integers(0, 2**63 - 1)),
}
any_message = st.one_of(list(MESSAGES.values()))


def assert_same_body(got: object, want: object) -> None:
    """Field-by-field equality; arrays compared as raw bits and checked for dtype/shape/flags."""
    assert type(got) is type(want)
    for f in dataclasses.fields(want):
        g, w = getattr(got, f.name), getattr(want, f.name)
        if isinstance(w, np.ndarray):
            assert isinstance(g, np.ndarray)
            assert g.dtype == np.float64 and g.ndim == 1
            assert not g.flags.writeable
            assert g.view(np.uint64).tolist() == w.view(np.uint64).tolist(), f.name
        elif isinstance(w, dict) and all(isinstance(x, float) for x in w.values()):
            assert {k: struct.pack("<d", x) for k, x in g.items()} == {
                k: struct.pack("<d", x) for k, x in w.items()
            }
        else:
            assert g == w, f.name
            assert type(g) is type(w), f.name


# ---- helpers to hand-build wire bytes -------------------------------------------------------


def ext(values: object, code: int = 1) -> msgpack.ExtType:
    return msgpack.ExtType(code, np.asarray(values, dtype="<f8").tobytes())


def raw(t: str, body: dict, **header: object) -> bytes:
    """Hand-built message bytes, independent of messages.encode."""
    obj = {"v": SCHEMA_VERSION, "t": t, "run": "r1", "src": "plant", "port": "state", "k": 7}
    obj.update(header)
    obj["b"] = body
    return msgpack.packb(obj)


def js_body(**changes: object) -> dict:
    body = {"q": ext([1.0, 2.0]), "dq": ext([0.0, 0.0]), "tau": ext([3.0, 4.0])}
    body["ee_pos"] = ext([0.1, 0.2, 0.3])
    body.update(changes)
    return body


def expect_error(data: bytes, field: str) -> DecodeError:
    with pytest.raises(DecodeError) as info:
        decode(data)
    assert info.value.field == field, str(info.value)
    return info.value


def js(**arrays: object) -> JointState:
    base = {"q": [1.0, 2.0], "dq": [0.0, 0.0], "tau": [3.0, 4.0], "ee_pos": [0.1, 0.2, 0.3]}
    base.update(arrays)
    return JointState(**{k: array(v) for k, v in base.items()})


def enc(body: object) -> bytes:
    return encode(body, run="r1", src="plant", port="state", k=7)


# ---- API surface ------------------------------------------------------------------------------


def test_payload_types_table_is_complete() -> None:
    assert set(PAYLOAD_TYPES) == {cls.__name__ for cls in MESSAGES}
    for name, cls in PAYLOAD_TYPES.items():
        assert cls.__name__ == name
        assert dataclasses.is_dataclass(cls)
        assert cls.__dataclass_params__.frozen
        assert hasattr(cls, "__slots__")
    assert SCHEMA_VERSION == 1 and MIN_SCHEMA_VERSION == 1
    for name in messages.__all__:
        assert hasattr(messages, name)


def test_array_helper_copies_and_freezes() -> None:
    src = np.arange(6, dtype=np.float32).reshape(2, 3)
    a = array(src)
    assert a.dtype == np.float64 and a.shape == (6,) and not a.flags.writeable
    src[0, 0] = 99
    assert a[0] == 0.0
    b = np.zeros(2)
    assert not np.shares_memory(array(b), b)
    assert b.flags.writeable  # the caller's array is left alone
    assert array(3.5).tolist() == [3.5]


def test_decode_error_shape_and_pickle() -> None:
    err = DecodeError("body.q", "expected finite values", {"k": 3})
    assert isinstance(err, ValueError)
    assert str(err) == "body.q: expected finite values"
    again = pickle.loads(pickle.dumps(err))
    assert again.field == "body.q" and again.reason == "expected finite values"
    assert again.header == {"k": 3}
    assert DecodeError("v", "x").header == {}


# ---- round trips --------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", list(MESSAGES), ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_round_trip_every_type(cls: type, data: st.DataObject) -> None:
    msg = data.draw(MESSAGES[cls])
    run, src, port = data.draw(text), data.draw(text), data.draw(text)
    k = data.draw(st.integers(-1, 2**63 - 1))
    env = decode(encode(msg, run=run, src=src, port=port, k=k))
    assert isinstance(env, Envelope)
    assert (env.run, env.src, env.port, env.k) == (run, src, port, k)
    assert_same_body(env.body, msg)
    assert env.body == msg  # the payload __eq__ is bit-exact too
    assert decode_as(encode(msg, run=run, src=src), cls).body == msg


def test_round_trip_special_floats_bit_exact() -> None:
    bits = np.array(SPECIAL_BITS, dtype=np.uint64)
    u = array(bits.view(np.float64))
    got = decode(enc(JointCommand("voltage", u))).body.u
    assert got.view(np.uint64).tolist() == bits.tolist()
    nv = NamedVector(tuple(f"x{i}" for i in range(len(bits))), u)
    assert decode(enc(nv)).body.values.view(np.uint64).tolist() == bits.tolist()


def test_defaults_and_fast_constructor_equivalence() -> None:
    env = decode(encode(Grant(5), run="r", src="orchestrator"))
    assert (env.port, env.k) == ("", -1)
    state = js()
    got = decode(enc(state))
    assert got == Envelope("r1", "plant", "state", 7, state)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.body.q = array([0.0])  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.k = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        got.body.q[0] = 5.0  # read-only


def test_encode_accepts_lists_tuples_and_other_dtypes() -> None:
    msg = JointState([1, 2], (3.0, 4.0), np.array([5, 6], dtype=np.float32), [[7.0, 8.0, 9.0]])
    body = decode(enc(msg)).body
    assert body.q.tolist() == [1.0, 2.0] and body.ee_pos.tolist() == [7.0, 8.0, 9.0]
    assert body.tau.dtype == np.float64
    step = StepDone("p", np.int64(3), np.bool_(True), [("c", 1, bytearray(b"x"))], {"n": 2})
    got = decode(enc(step)).body
    assert got.k == 3 and got.final is True and got.records == (("c", 1, b"x"),)
    assert got.stats == {"n": 2.0} and type(got.stats["n"]) is float


def test_encode_rejects_foreign_objects() -> None:
    with pytest.raises(TypeError):
        encode({"q": [1.0]}, run="r", src="s")
    with pytest.raises(TypeError):
        encode(Grant(1), run=None, src="s")  # type: ignore[arg-type]


# ---- schema versions --------------------------------------------------------------------------


def test_current_version_decodes() -> None:
    assert decode(raw("Grant", {"until": 3})).body == Grant(3)


def test_newer_version_is_rejected() -> None:
    err = expect_error(raw("Grant", {"until": 3}, v=7), "v")
    assert "schema version 7 is newer than this build reads (1); upgrade cosim" in err.reason
    # the rest of the header is still reported
    assert err.header == {"t": "Grant", "run": "r1", "src": "plant", "port": "state", "k": 7}


def test_older_version_is_rejected() -> None:
    err = expect_error(raw("Grant", {"until": 3}, v=MIN_SCHEMA_VERSION - 1), "v")
    assert "older" in err.reason and str(MIN_SCHEMA_VERSION) in err.reason


@pytest.mark.parametrize("v", ["1", 1.0, True, None])
def test_version_must_be_int(v: object) -> None:
    expect_error(raw("Grant", {"until": 3}, v=v), "v")


# ---- validation rules: every error names its field ------------------------------------------

CASES = [
    # envelope
    ("unknown type", raw("Bogus", {}), "t"),
    ("type not str", raw(3, {}), "t"),  # type: ignore[arg-type]
    ("run not str", raw("Grant", {"until": 1}, run=5), "run"),
    ("src not str", raw("Grant", {"until": 1}, src=None), "src"),
    ("port not str", raw("Grant", {"until": 1}, port=b"x"), "port"),
    ("k not int", raw("Grant", {"until": 1}, k="7"), "k"),
    ("k bool", raw("Grant", {"until": 1}, k=True), "k"),
    ("k below -1", raw("Grant", {"until": 1}, k=-2), "k"),
    ("unknown envelope key", raw("Grant", {"until": 1}, extra=1), "extra"),
    ("body not a map", raw("Grant", [1]), "body"),  # type: ignore[arg-type]
    (
        "missing run",
        msgpack.packb({"v": 1, "t": "Probe", "src": "", "port": "", "k": -1, "b": {"nonce": 1}}),
        "run",
    ),
    (
        "missing body",
        msgpack.packb({"v": 1, "t": "Probe", "run": "", "src": "", "port": "", "k": -1}),
        "body",
    ),
    (
        "missing v",
        msgpack.packb({"t": "Probe", "run": "", "src": "", "port": "", "k": -1, "b": {"nonce": 1}}),
        "v",
    ),
    ("top level list", msgpack.packb([1, 2]), "<bytes>"),
    ("empty input", b"", "<bytes>"),
    ("trailing bytes", raw("Grant", {"until": 1}) + b"\x00", "<bytes>"),
    ("bytes map key", msgpack.packb({b"v": 1}), "v"),
    # body fields: missing / unknown
    (
        "missing field",
        raw("JointState", {k: v for k, v in js_body().items() if k != "tau"}),
        "body.tau",
    ),
    ("unknown field", raw("Grant", {"until": 1, "extra": 2}), "body.extra"),
    # JointState
    ("dq length", raw("JointState", js_body(dq=ext([1.0, 2.0, 3.0]))), "body.dq"),
    ("tau length", raw("JointState", js_body(tau=ext([1.0]))), "body.tau"),
    ("ee_pos length", raw("JointState", js_body(ee_pos=ext([1.0, 2.0]))), "body.ee_pos"),
    ("empty q", raw("JointState", js_body(q=ext([]), dq=ext([]), tau=ext([]))), "body.q"),
    ("nan q", raw("JointState", js_body(q=ext([1.0, math.nan]))), "body.q"),
    ("inf dq", raw("JointState", js_body(dq=ext([math.inf, 0.0]))), "body.dq"),
    ("-inf tau", raw("JointState", js_body(tau=ext([0.0, -math.inf]))), "body.tau"),
    ("nan ee_pos", raw("JointState", js_body(ee_pos=ext([0.0, 0.0, math.nan]))), "body.ee_pos"),
    ("wrong ext code", raw("JointState", js_body(q=ext([1.0, 2.0], code=2))), "body.q"),
    ("timestamp ext", raw("JointState", js_body(dq=msgpack.Timestamp(1, 0))), "body.dq"),
    (
        "ext not multiple of 8",
        raw("JointState", js_body(q=msgpack.ExtType(1, b"1234567"))),
        "body.q",
    ),
    ("list instead of ext", raw("JointState", js_body(q=[1.0, 2.0])), "body.q"),
    ("bytes instead of ext", raw("JointState", js_body(tau=b"\x00" * 16)), "body.tau"),
    # JointCommand
    ("bad mode", raw("JointCommand", {"mode": "position", "u": ext([1.0])}), "body.mode"),
    ("mode not str", raw("JointCommand", {"mode": 1, "u": ext([1.0])}), "body.mode"),
    ("empty u", raw("JointCommand", {"mode": "torque", "u": ext([])}), "body.u"),
    ("u wrong code", raw("JointCommand", {"mode": "torque", "u": ext([1.0], 5)}), "body.u"),
    # Wrench
    (
        "empty site",
        raw("Wrench", {"site": "", "force": ext([0.0] * 3), "torque": ext([0.0] * 3)}),
        "body.site",
    ),
    (
        "force length",
        raw("Wrench", {"site": "s", "force": ext([0.0] * 2), "torque": ext([0.0] * 3)}),
        "body.force",
    ),
    (
        "nan torque",
        raw("Wrench", {"site": "s", "force": ext([0.0] * 3), "torque": ext([0.0, math.nan, 0.0])}),
        "body.torque",
    ),
    # NamedVector
    (
        "names length",
        raw("NamedVector", {"names": ["a", "b"], "values": ext([1.0])}),
        "body.values",
    ),
    (
        "duplicate names",
        raw("NamedVector", {"names": ["a", "a"], "values": ext([1.0, 2.0])}),
        "body.names[1]",
    ),
    ("empty name", raw("NamedVector", {"names": [""], "values": ext([1.0])}), "body.names[0]"),
    ("name not str", raw("NamedVector", {"names": [1], "values": ext([1.0])}), "body.names[0]"),
    (
        "names not array",
        raw("NamedVector", {"names": "ab", "values": ext([1.0, 2.0])}),
        "body.names",
    ),
    # Hello
    (
        "pid bool",
        raw("Hello", {"participant": "p", "pid": True, "host": "h", "ready": True, "versions": {}}),
        "body.pid",
    ),
    (
        "ready int",
        raw("Hello", {"participant": "p", "pid": 1, "host": "h", "ready": 1, "versions": {}}),
        "body.ready",
    ),
    (
        "version value",
        raw(
            "Hello",
            {"participant": "p", "pid": 1, "host": "h", "ready": True, "versions": {"numpy": 2}},
        ),
        "body.versions['numpy']",
    ),
    (
        "version key bytes",
        raw(
            "Hello",
            {"participant": "p", "pid": 1, "host": "h", "ready": True, "versions": {b"np": "2"}},
        ),
        "body.versions",
    ),
    (
        "versions not map",
        raw("Hello", {"participant": "p", "pid": 1, "host": "h", "ready": True, "versions": ["x"]}),
        "body.versions",
    ),
    # Configure / Grant / Abort / Probe
    (
        "toml not str",
        raw("Configure", {"run_id": "r", "participant": "p", "experiment_toml": b"x"}),
        "body.experiment_toml",
    ),
    ("negative until", raw("Grant", {"until": -1}), "body.until"),
    ("until float", raw("Grant", {"until": 1.0}), "body.until"),
    ("step str", raw("Abort", {"reason": "x", "participant": "p", "step": "3"}), "body.step"),
    ("nonce nil", raw("Probe", {"nonce": None}), "body.nonce"),
    # StepDone, including nested values
    (
        "k below -1",
        raw("StepDone", {"participant": "p", "k": -2, "final": False, "records": [], "stats": {}}),
        "body.k",
    ),
    (
        "record shape",
        raw(
            "StepDone",
            {"participant": "p", "k": 0, "final": False, "records": [["c", 1]], "stats": {}},
        ),
        "body.records[0]",
    ),
    (
        "record data str",
        raw(
            "StepDone",
            {
                "participant": "p",
                "k": 0,
                "final": False,
                "records": [["c", 1, b"ok"], ["c", 2, "no"]],
                "stats": {},
            },
        ),
        "body.records[1].data",
    ),
    (
        "record channel",
        raw(
            "StepDone",
            {"participant": "p", "k": 0, "final": False, "records": [[None, 1, b""]], "stats": {}},
        ),
        "body.records[0].channel",
    ),
    (
        "record step",
        raw(
            "StepDone",
            {"participant": "p", "k": 0, "final": False, "records": [["c", 1.5, b""]], "stats": {}},
        ),
        "body.records[0].step",
    ),
    (
        "records not array",
        raw("StepDone", {"participant": "p", "k": 0, "final": False, "records": {}, "stats": {}}),
        "body.records",
    ),
    (
        "stat nan",
        raw(
            "StepDone",
            {"participant": "p", "k": 0, "final": True, "records": [], "stats": {"rtf": math.nan}},
        ),
        "body.stats['rtf']",
    ),
    (
        "stat str",
        raw(
            "StepDone",
            {"participant": "p", "k": 0, "final": True, "records": [], "stats": {"rtf": "fast"}},
        ),
        "body.stats['rtf']",
    ),
    (
        "final nil",
        raw("StepDone", {"participant": "p", "k": 0, "final": None, "records": [], "stats": {}}),
        "body.final",
    ),
]


@pytest.mark.parametrize(("data", "field"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_validation_names_field(data: bytes, field: str) -> None:
    err = expect_error(data, field)
    assert str(err) == f"{err.field}: {err.reason}" and err.reason


def test_messages_built_with_encode_are_validated_at_decode() -> None:
    # constructors and encode do not validate; decode does
    expect_error(enc(js(q=[1.0, 2.0], dq=[1.0, 2.0, 3.0])), "body.dq")
    expect_error(enc(js(q=[1.0, math.inf])), "body.q")
    expect_error(enc(JointCommand("speed", array([1.0]))), "body.mode")
    expect_error(enc(NamedVector(("a",), array([1.0, 2.0]))), "body.values")
    expect_error(enc(StepDone("p", 0, False, (), {"x": math.inf})), "body.stats['x']")


def test_joint_command_with_nan_decodes() -> None:
    u = array([math.nan, math.inf, -math.inf, 1.0])
    body = decode(enc(JointCommand("torque", u))).body
    assert body.u.tobytes() == u.tobytes()
    nv = decode(enc(NamedVector(("a",), array([math.nan])))).body
    assert math.isnan(nv.values[0])


def test_large_finite_values_are_not_mistaken_for_overflow() -> None:
    big = [1.7e308, 1.7e308]
    body = decode(enc(js(q=big, dq=big, tau=big, ee_pos=[1.7e308] * 3))).body
    assert body.q.tolist() == big
    many = [1.0] * 300  # long arrays take the numpy finiteness path
    assert len(decode(enc(js(q=many, dq=many, tau=many))).body.q) == 300
    expect_error(enc(js(q=many, dq=many, tau=many[:-1] + [math.nan])), "body.tau")


def test_error_header_reports_what_was_readable() -> None:
    err = expect_error(raw("JointState", js_body(q=ext([1.0, math.nan]))), "body.q")
    assert err.header == {
        "v": 1,
        "t": "JointState",
        "run": "r1",
        "src": "plant",
        "port": "state",
        "k": 7,
    }
    err = expect_error(raw("Bogus", {}), "t")
    assert err.header == {"v": 1, "run": "r1", "src": "plant", "port": "state", "k": 7}
    assert expect_error(b"\xc1", "<bytes>").header == {}
    assert "nan" in expect_error(enc(js(q=[1.0, math.nan])), "body.q").reason


def test_unknown_field_error_names_all_unknown_fields() -> None:
    err = expect_error(raw("Probe", {"nonce": 1, "zeta": 0, "alpha": 0}), "body.alpha")
    assert "'alpha'" in err.reason and "'zeta'" in err.reason


@pytest.mark.parametrize("data", [None, "text", 12, [1, 2], memoryview(b"\x01")])
def test_non_bytes_input_raises_decode_error(data: object) -> None:
    with pytest.raises(DecodeError):
        decode(data)  # type: ignore[arg-type]


def test_negative_ext_codes_are_rejected() -> None:
    # msgpack-python cannot build negative (reserved) ext codes, so patch the bytes: the q field
    # is the first fixext-16 (0xd8) with code 1; rewrite its code byte to -2.
    data = bytearray(raw("JointState", js_body()))
    i = data.index(b"\xd8\x01")
    data[i + 1] = 0xFE
    err = expect_error(bytes(data), "body.q")
    assert "ext code -2" in err.reason
    data[i + 1] = 0xFF  # -1 is the msgpack timestamp: 16 bytes of zeros is an invalid one
    decode_or_reject(bytes(data))


def test_deep_nesting_raises_decode_error() -> None:
    expect_error(b"\x91" * 100_000 + b"\xc0", "<bytes>")
    expect_error(b"\xdd\xff\xff\xff\xff", "<bytes>")  # claims 4G elements, has none


# ---- decode_as ------------------------------------------------------------------------------


def test_decode_as() -> None:
    data = enc(Grant(4))
    assert decode_as(data, Grant).body == Grant(4)
    with pytest.raises(DecodeError) as info:
        decode_as(data, JointState)
    assert info.value.field == "t"
    assert "JointState" in info.value.reason and "Grant" in info.value.reason
    assert info.value.header["k"] == 7 and info.value.header["t"] == "Grant"
    with pytest.raises(TypeError):
        decode_as(data, dict)
    with pytest.raises(DecodeError):
        decode_as(b"junk", Grant)


# ---- fuzzing: only DecodeError, never anything else -----------------------------------------


def decode_or_reject(data: bytes) -> Envelope | None:
    try:
        return decode(data)
    except DecodeError as err:
        assert isinstance(err.field, str) and isinstance(err.reason, str)
        assert isinstance(err.header, dict)
        return None


@FUZZ
@given(st.binary(max_size=200))
def test_random_bytes(data: bytes) -> None:
    decode_or_reject(data)


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(enc(draw(any_message)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "truncate", "insert", "delete"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.integers(0, 255))
        elif op == "truncate":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del data[i : i + draw(st.integers(1, 8))]
    return bytes(data)


@FUZZ
@given(mutated())
def test_mutated_messages(data: bytes) -> None:
    decode_or_reject(data)


# arbitrary msgpack values, to splice into otherwise valid messages
msgpack_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        st.floats(),
        text,
        st.binary(max_size=16),
        st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=24)),
        st.builds(msgpack.Timestamp, st.integers(0, 2**34 - 1), st.integers(0, 999_999_999)),
    ),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(text, inner, max_size=4)),
    max_leaves=8,
)


@FUZZ
@given(any_message, st.data())
def test_spliced_values(msg: object, data: st.DataObject) -> None:
    """Replace one value anywhere in a valid message (incl. nested ones) with junk."""
    obj = msgpack.unpackb(enc(msg))
    paths: list[tuple] = []

    def walk(node: object, path: tuple) -> None:
        paths.append(path)
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, (*path, key))
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, (*path, i))

    walk(obj, ())
    path = data.draw(st.sampled_from(paths[1:]))
    parent = obj
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = data.draw(msgpack_values)
    result = decode_or_reject(msgpack.packb(obj))
    if result is not None:
        assert type(result.body) is type(msg)


# ---- JSON views -------------------------------------------------------------------------------


def same_float_bits(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


@FAST
@given(any_message)
def test_to_jsonable_round_trips_through_json(msg: object) -> None:
    plain = to_jsonable(msg)
    back = json.loads(json.dumps(plain))
    assert set(back) == {f.name for f in dataclasses.fields(msg)}
    for f in dataclasses.fields(msg):
        value, got = getattr(msg, f.name), back[f.name]
        if isinstance(value, np.ndarray):
            assert len(got) == len(value)
            for x, y in zip(value.tolist(), got, strict=True):
                assert isinstance(y, float)
                if math.isfinite(x):
                    assert same_float_bits(x, y)
        elif f.name == "records":
            assert [(c, s, base64.b64decode(d)) for c, s, d in got] == list(value)
        elif f.name == "stats":
            assert all(same_float_bits(value[k], got[k]) for k in value)
        elif f.name == "names":
            assert tuple(got) == value
        else:
            assert got == value


def test_to_jsonable_rejects_non_messages() -> None:
    with pytest.raises(TypeError):
        to_jsonable(object())


@pytest.mark.parametrize("cls", list(MESSAGES), ids=lambda c: c.__name__)
def test_json_schema_has_each_field(cls: type) -> None:
    schema = json_schema(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    assert schema["type"] == "object"
    assert "2020-12" in schema["$schema"]
    assert list(schema["properties"]) == names
    assert schema["required"] == names
    json.dumps(schema)
    schema["properties"].clear()  # callers may mutate their copy
    assert list(json_schema(cls)["properties"]) == names


@FAST
@given(any_message)
def test_to_jsonable_matches_json_schema(msg: object) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.Draft202012Validator(json_schema(type(msg))).validate(to_jsonable(msg))


def test_matrix_shape_and_finiteness_are_checked_naming_the_field():
    good = msgpack.unpackb(encode(Matrix(2, 2, array([1, 2, 3, 4])), run="r", src="s"),
                           raw=False)
    short = dict(good, b=dict(good["b"], rows=3))
    with pytest.raises(DecodeError) as info:
        decode(msgpack.packb(short, use_bin_type=True))
    assert info.value.field == "body.values" and "rows x cols" in info.value.reason
    with pytest.raises(DecodeError) as info:
        decode(encode(Matrix(1, 2, array([1.0, float("nan")])), run="r", src="s"))
    assert info.value.field == "body.values"
    assert decode(encode(Matrix(2, 2, array([1, 2, 3, 4])), run="r", src="s")).body \
        .as_array().tolist() == [[1, 2], [3, 4]]


def test_prediction_lengths_must_match_rows_times_outputs():
    with pytest.raises(DecodeError) as info:
        decode(encode(Prediction(2, 1, array([1.0, 2.0]), array([0.1])), run="r", src="s"))
    assert info.value.field == "body.variance"


def _non_finite_as_null(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [_non_finite_as_null(v) for v in value]
    if isinstance(value, dict):
        return {k: _non_finite_as_null(v) for k, v in value.items()}
    return value


@FAST
@given(any_message, st.integers(-1, 2**40))
def test_to_json_bytes_is_the_json_of_to_jsonable_with_the_step(msg: object, k: int) -> None:
    # The recorder's fast path (orjson) says what the stdlib says of to_jsonable, float bits
    # included (repr tells -0.0 from 0.0), with non-finite values as null.
    want = _non_finite_as_null({**to_jsonable(msg), "k": k})
    got = json.loads(to_json_bytes(msg, k))
    assert list(got) == list(want)
    assert json.dumps(got) == json.dumps(want)
    jsonschema = pytest.importorskip("jsonschema")
    schema = json_schema(type(msg))
    schema["properties"]["k"] = {"type": "integer"}
    jsonschema.Draft202012Validator(schema).validate(got)
