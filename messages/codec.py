"""msgpack wire codec: versioned envelope, per-type encoders, validating decoders, JSON views."""

from __future__ import annotations

import base64
import copy
import math
import operator
import sys
import threading
from collections.abc import Callable

import msgpack
import numpy as np

from .types import (
    PAYLOAD_TYPES,
    Abort,
    Configure,
    Envelope,
    Grant,
    Hello,
    JointCommand,
    JointState,
    Matrix,
    NamedVector,
    Prediction,
    Probe,
    Status,
    StepDone,
    Wrench,
)

__all__ = [
    "ARRAY_EXT_CODE",
    "MIN_SCHEMA_VERSION",
    "SCHEMA_VERSION",
    "DecodeError",
    "decode",
    "decode_as",
    "encode",
    "json_schema",
    "to_jsonable",
]

SCHEMA_VERSION: int = 1  # current version written into every message
MIN_SCHEMA_VERSION: int = 1  # oldest version this build still reads

ARRAY_EXT_CODE: int = 1  # msgpack ExtType code: raw little-endian float64 bytes

_ENVELOPE_KEYS = ("v", "t", "run", "src", "port", "k", "b")
_ENVELOPE_KEY_SET = frozenset(_ENVELOPE_KEYS)


class DecodeError(ValueError):
    """The one typed error decode raises; ``str(err) == f"{field}: {reason}"``."""

    field: str
    reason: str
    header: dict

    def __init__(self, field: str, reason: str, header: dict | None = None) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason
        self.header = {} if header is None else header

    def __str__(self) -> str:
        return f"{self.field}: {self.reason}"

    def __reduce__(self) -> tuple:
        # The default reduce would call DecodeError(message) and lose field/reason/header when
        # the error crosses a process boundary.
        return (type(self), (self.field, self.reason, self.header))


# --------------------------------------------------------------------------------------------
# encoding

# Little-endian on the wire whatever the host; on little-endian hosts this equals float64 so
# np.asarray does not copy.
_F8 = np.dtype("<f8")
_asarray = np.asarray
_ExtType = msgpack.ExtType
_tuple_new = tuple.__new__
_index = operator.index


def _ext(values: object) -> msgpack.ExtType:
    # ExtType.__new__ re-checks code and data in Python (~250 ns per array); both are known good
    # here, so build the namedtuple directly. The dtype is passed positionally because the
    # keyword form is several times slower in numpy 2. tobytes() flattens in C order == ravel.
    return _tuple_new(_ExtType, (ARRAY_EXT_CODE, _asarray(values, _F8).tobytes()))


def _enc_joint_state(m: JointState) -> dict:
    return {"q": _ext(m.q), "dq": _ext(m.dq), "tau": _ext(m.tau), "ee_pos": _ext(m.ee_pos)}


def _enc_joint_command(m: JointCommand) -> dict:
    return {"mode": m.mode, "u": _ext(m.u)}


def _enc_wrench(m: Wrench) -> dict:
    return {"site": m.site, "force": _ext(m.force), "torque": _ext(m.torque)}


def _enc_named_vector(m: NamedVector) -> dict:
    return {"names": tuple(m.names), "values": _ext(m.values)}


def _enc_matrix(m: Matrix) -> dict:
    return {"rows": _index(m.rows), "cols": _index(m.cols), "values": _ext(m.values)}


def _enc_prediction(m: Prediction) -> dict:
    return {"rows": _index(m.rows), "outputs": _index(m.outputs), "mean": _ext(m.mean),
            "variance": _ext(m.variance)}


def _enc_hello(m: Hello) -> dict:
    # index()/bool()/dict() turn numpy scalars and Mapping types into what msgpack can pack.
    return {
        "participant": m.participant,
        "pid": _index(m.pid),
        "host": m.host,
        "ready": bool(m.ready),
        "versions": dict(m.versions),
    }


def _enc_configure(m: Configure) -> dict:
    return {"run_id": m.run_id, "participant": m.participant, "experiment_toml": m.experiment_toml}


def _enc_grant(m: Grant) -> dict:
    return {"until": _index(m.until)}


def _enc_step_done(m: StepDone) -> dict:
    return {
        "participant": m.participant,
        "k": _index(m.k),
        "final": bool(m.final),
        # bytes() normalises bytearray/memoryview so the receiver always sees msgpack bin
        "records": [(ch, _index(step), bytes(data)) for ch, step, data in m.records],
        # float() so that ints and numpy scalars in stats go out as msgpack float64
        "stats": {name: float(value) for name, value in m.stats.items()},
    }


def _enc_abort(m: Abort) -> dict:
    return {"reason": m.reason, "participant": m.participant, "step": _index(m.step)}


def _enc_status(m: Status) -> dict:
    return {"participant": m.participant, "step": _index(m.step),
            "last_done": _index(m.last_done), "phase": m.phase, "waiting_on": m.waiting_on}


def _enc_probe(m: Probe) -> dict:
    return {"nonce": _index(m.nonce)}


_ENCODERS: dict[type, tuple[str, Callable[[object], dict]]] = {
    JointState: ("JointState", _enc_joint_state),
    JointCommand: ("JointCommand", _enc_joint_command),
    Wrench: ("Wrench", _enc_wrench),
    NamedVector: ("NamedVector", _enc_named_vector),
    Matrix: ("Matrix", _enc_matrix),
    Prediction: ("Prediction", _enc_prediction),
    Hello: ("Hello", _enc_hello),
    Configure: ("Configure", _enc_configure),
    Grant: ("Grant", _enc_grant),
    StepDone: ("StepDone", _enc_step_done),
    Abort: ("Abort", _enc_abort),
    Status: ("Status", _enc_status),
    Probe: ("Probe", _enc_probe),
}

# One Packer per thread: reusing a Packer saves ~30% over packb, but a Packer is not safe to
# share between threads (transport callbacks may encode concurrently).
_local = threading.local()


def _pack(obj: dict) -> bytes:
    try:
        packer = _local.packer
    except AttributeError:
        packer = _local.packer = msgpack.Packer()
    return packer.pack(obj)


def _encoder_for(body: object) -> tuple[str, Callable[[object], dict]]:
    for cls in type(body).__mro__:
        if cls in _ENCODERS:
            return _ENCODERS[cls]
    raise TypeError(f"cannot encode {type(body).__name__}: not one of {', '.join(PAYLOAD_TYPES)}")


def _check_header_args(run: object, src: object, port: object) -> None:
    for name, value in (("run", run), ("src", src), ("port", port)):
        if not isinstance(value, str):
            raise TypeError(f"{name} must be str, got {type(value).__name__}")


def encode(body: object, *, run: str, src: str, port: str = "", k: int = -1) -> bytes:
    """Encode one payload instance with its envelope header into msgpack bytes.

    Bodies are not validated here (that is the receiver's decode); only the types msgpack
    itself needs are coerced.
    """
    entry = _ENCODERS.get(type(body))
    if entry is None:
        entry = _encoder_for(body)
    if type(run) is not str or type(src) is not str or type(port) is not str:
        _check_header_args(run, src, port)
    name, enc = entry
    return _pack(
        {
            "v": SCHEMA_VERSION,
            "t": name,
            "run": run,
            "src": src,
            "port": port,
            "k": _index(k),
            "b": enc(body),
        }
    )


# --------------------------------------------------------------------------------------------
# decoding


# ext_hook=slice: msgpack calls ext_hook(code, data) for every ext value, and a Python hook
# function costs ~0.3 us per array, most of the decode budget. The C builtin slice(code, data)
# just stores both (start=code, stop=data), so the per-type decoders turn the bytes into arrays
# themselves. unpackb never yields a slice for anything else, so "slice" means "an ext value".
_EXT_HOOK = slice
_slice = slice

if sys.byteorder == "little":
    # frombuffer over the immutable bytes object gives a read-only array without a copy
    _f64 = np.frombuffer
else:  # pragma: no cover - no big-endian CI host

    def _f64(data: bytes, dtype: np.dtype) -> np.ndarray:
        # convert to native float64 so callers always see dtype == np.float64
        out = np.frombuffer(data, dtype).astype(np.float64)
        out.flags.writeable = False
        return out


_unpackb = msgpack.unpackb


def _got(x: object) -> str:
    """Describe a decoded msgpack value for error messages."""
    if x is None:
        return "nil"
    if type(x) is _slice:
        if x.start == ARRAY_EXT_CODE:
            return f"ext code 1 with {len(x.stop)} bytes (not a whole number of float64)"
        return f"ext code {x.start} ({len(x.stop)} bytes)"
    if isinstance(x, bool | int | float | str | bytes):
        text = repr(x)
        if len(text) > 40:
            text = text[:37] + "..."
        kind = {bool: "bool", int: "int", float: "float", str: "str", bytes: "bytes"}.get(
            type(x), type(x).__name__
        )
        return f"{kind} {text}"
    if isinstance(x, tuple):
        return f"array of length {len(x)}"
    if isinstance(x, dict):
        return f"map of size {len(x)}"
    return type(x).__name__  # e.g. msgpack Timestamp


def _header_error(obj: dict) -> DecodeError:
    """Slow path: find the first invalid envelope field; keep every individually valid one."""
    header: dict = {}
    problems: list[tuple[str, str]] = []

    if "v" not in obj:
        problems.append(("v", "missing"))
    else:
        v = obj["v"]
        if type(v) is not int:
            problems.append(("v", f"expected int, got {_got(v)}"))
        elif v > SCHEMA_VERSION:
            problems.append(
                (
                    "v",
                    f"schema version {v} is newer than this build reads ({SCHEMA_VERSION}); "
                    "upgrade cosim",
                )
            )
        elif v < MIN_SCHEMA_VERSION:
            problems.append(
                (
                    "v",
                    f"schema version {v} is older than this build still reads "
                    f"({MIN_SCHEMA_VERSION}); upgrade the sender",
                )
            )
        else:
            header["v"] = v

    if "t" not in obj:
        problems.append(("t", "missing"))
    else:
        t = obj["t"]
        if type(t) is not str:
            problems.append(("t", f"expected str, got {_got(t)}"))
        elif t not in _DECODERS:
            problems.append(
                ("t", f"unknown message type {t!r}; expected one of {', '.join(_DECODERS)}")
            )
        else:
            header["t"] = t

    for key in ("run", "src", "port"):
        if key not in obj:
            problems.append((key, "missing"))
        elif type(obj[key]) is not str:
            problems.append((key, f"expected str, got {_got(obj[key])}"))
        else:
            header[key] = obj[key]

    if "k" not in obj:
        problems.append(("k", "missing"))
    else:
        k = obj["k"]
        if type(k) is not int:
            problems.append(("k", f"expected int, got {_got(k)}"))
        elif k < -1:
            problems.append(("k", f"expected int >= -1, got {k}"))
        else:
            header["k"] = k

    unknown = sorted((key for key in obj if key not in _ENVELOPE_KEY_SET), key=repr)
    if unknown:
        problems.append(
            (
                str(unknown[0]),
                f"unknown envelope field(s) {', '.join(map(repr, unknown))}; "
                f"expected {', '.join(_ENVELOPE_KEYS)}",
            )
        )

    if "b" not in obj:
        problems.append(("body", "missing"))
    elif type(obj["b"]) is not dict:
        problems.append(("body", f"expected map, got {_got(obj['b'])}"))

    if not problems:  # unreachable while the fast path and this function agree
        problems.append(("<bytes>", "invalid envelope"))
    field, reason = problems[0]
    return DecodeError(field, reason, header)


# ---- body field validators (each raises DecodeError naming the field) -----------------------

_isfinite = math.isfinite
_np_isfinite = np.isfinite


def _keys_error(b: dict, type_name: str, fields: tuple[str, ...]) -> DecodeError:
    for name in fields:
        if name not in b:
            return DecodeError(f"body.{name}", "missing")
    unknown = sorted((key for key in b if key not in fields), key=repr)
    return DecodeError(
        f"body.{unknown[0]}",
        f"unknown field(s) {', '.join(map(repr, unknown))}; {type_name} has {', '.join(fields)}",
    )


def _finite_list(values: list[float]) -> bool:
    # A finite sum proves every element finite (NaN/inf propagate) in one C-level pass, far
    # cheaper than a numpy ufunc call on short arrays. A non-finite sum may also be overflow of
    # huge finite values, so only then pay for the element-wise check.
    return _isfinite(sum(values)) or all(map(_isfinite, values))


def _finite(a: np.ndarray) -> bool:
    if len(a) <= 256:
        return _finite_list(a.tolist())
    return bool(_np_isfinite(a).all())


def _not_finite(field: str, a: np.ndarray) -> DecodeError:
    idx = int(np.flatnonzero(~np.isfinite(a))[0])
    return DecodeError(field, f"expected finite values, got {a[idx]!r} at index {idx}")


def _array(x: object, field: str) -> np.ndarray:
    """Turn a decoded ext value (a slice, see _EXT_HOOK) into a read-only float64 array."""
    if type(x) is _slice and x.start == ARRAY_EXT_CODE and not len(x.stop) & 7:
        return _f64(x.stop, _F8)
    raise DecodeError(field, f"expected float64 array (ext code 1), got {_got(x)}")


def _length(a: np.ndarray, field: str, expected: int, why: str = "") -> None:
    if len(a) != expected:
        raise DecodeError(field, f"expected length {expected}{why}, got {len(a)}")


def _nonempty(a: np.ndarray, field: str) -> None:
    if not len(a):
        raise DecodeError(field, "expected length >= 1, got 0")


def _str(x: object, field: str) -> str:
    if type(x) is not str:
        raise DecodeError(field, f"expected str, got {_got(x)}")
    return x


def _nonempty_str(x: object, field: str) -> str:
    if type(x) is not str:
        raise DecodeError(field, f"expected non-empty str, got {_got(x)}")
    if not x:
        raise DecodeError(field, "expected non-empty str, got ''")
    return x


def _int(x: object, field: str, minimum: int | None = None) -> int:
    # type() rather than isinstance(): msgpack bools are Python bools, a subclass of int
    if type(x) is not int:
        raise DecodeError(field, f"expected int, got {_got(x)}")
    if minimum is not None and x < minimum:
        raise DecodeError(field, f"expected int >= {minimum}, got {x}")
    return x


def _bool(x: object, field: str) -> bool:
    if type(x) is not bool:
        raise DecodeError(field, f"expected bool, got {_got(x)}")
    return x


def _map(x: object, field: str) -> dict:
    if type(x) is not dict:
        raise DecodeError(field, f"expected map, got {_got(x)}")
    for key in x:
        if type(key) is not str:
            raise DecodeError(field, f"expected str keys, got {_got(key)}")
    return x


# ---- fast constructors for the hot path ------------------------------------------------------
# A frozen dataclass __init__ goes through object.__setattr__ per field (~0.15 us each); setting
# the slot descriptors directly halves that. Only for the 1 kHz types; equivalent to cls(...)
# because these classes have no __post_init__ (tests check equality with the normal path).
_new = object.__new__
_set_run, _set_src, _set_port, _set_k, _set_body = (
    Envelope.__dict__[name].__set__ for name in ("run", "src", "port", "k", "body")
)
_set_q, _set_dq, _set_tau, _set_ee = (
    JointState.__dict__[name].__set__ for name in ("q", "dq", "tau", "ee_pos")
)
_set_mode, _set_u = (JointCommand.__dict__[name].__set__ for name in ("mode", "u"))


def _make_envelope(run: str, src: str, port: str, k: int, body: object) -> Envelope:
    env = _new(Envelope)
    _set_run(env, run)
    _set_src(env, src)
    _set_port(env, port)
    _set_k(env, k)
    _set_body(env, body)
    return env


def _make_joint_state(q: np.ndarray, dq: np.ndarray, tau: np.ndarray, ee: np.ndarray) -> JointState:
    msg = _new(JointState)
    _set_q(msg, q)
    _set_dq(msg, dq)
    _set_tau(msg, tau)
    _set_ee(msg, ee)
    return msg


def _make_joint_command(mode: str, u: np.ndarray) -> JointCommand:
    msg = _new(JointCommand)
    _set_mode(msg, mode)
    _set_u(msg, u)
    return msg


# ---- per-type body decoders ----------------------------------------------------------------

_JS_FIELDS = ("q", "dq", "tau", "ee_pos")
_JS_KEYS = frozenset(_JS_FIELDS)


def _dec_joint_state(b: dict) -> JointState:
    if b.keys() != _JS_KEYS:
        raise _keys_error(b, "JointState", _JS_FIELDS)
    q = b["q"]
    dq = b["dq"]
    tau = b["tau"]
    ee = b["ee_pos"]
    # Hot path: one combined test for the common valid case, checked on the raw ext values
    # before any array exists; the slow branch re-checks field by field to name the culprit.
    if (
        type(q) is _slice
        and type(dq) is _slice
        and type(tau) is _slice
        and type(ee) is _slice
        and q.start == dq.start == tau.start == ee.start == ARRAY_EXT_CODE
        and 0 < len(q.stop) == len(dq.stop) == len(tau.stop)
        and not len(q.stop) & 7
        and len(ee.stop) == 24
    ):
        q = _f64(q.stop, _F8)
        dq = _f64(dq.stop, _F8)
        tau = _f64(tau.stop, _F8)
        ee = _f64(ee.stop, _F8)
    else:
        q = _array(q, "body.q")
        _nonempty(q, "body.q")
        n = len(q)
        dq = _array(dq, "body.dq")
        _length(dq, "body.dq", n, " (same as q)")
        tau = _array(tau, "body.tau")
        _length(tau, "body.tau", n, " (same as q)")
        ee = _array(ee, "body.ee_pos")
        _length(ee, "body.ee_pos", 3)
    if not _finite_list(q.tolist() + dq.tolist() + tau.tolist() + ee.tolist()):
        for name, a in (("q", q), ("dq", dq), ("tau", tau), ("ee_pos", ee)):
            if not _finite(a):
                raise _not_finite(f"body.{name}", a)
    return _make_joint_state(q, dq, tau, ee)


_JC_FIELDS = ("mode", "u")
_JC_KEYS = frozenset(_JC_FIELDS)
_JC_MODES = ("torque", "voltage")


def _dec_joint_command(b: dict) -> JointCommand:
    if b.keys() != _JC_KEYS:
        raise _keys_error(b, "JointCommand", _JC_FIELDS)
    mode = b["mode"]
    if type(mode) is not str or mode not in _JC_MODES:
        raise DecodeError("body.mode", f"expected 'torque' or 'voltage', got {_got(mode)}")
    u = _array(b["u"], "body.u")
    _nonempty(u, "body.u")
    # Finiteness deliberately not checked: the plant must see and count non-finite commands.
    return _make_joint_command(mode, u)


_WR_FIELDS = ("site", "force", "torque")
_WR_KEYS = frozenset(_WR_FIELDS)


def _dec_wrench(b: dict) -> Wrench:
    if b.keys() != _WR_KEYS:
        raise _keys_error(b, "Wrench", _WR_FIELDS)
    site = _nonempty_str(b["site"], "body.site")
    force = _array(b["force"], "body.force")
    _length(force, "body.force", 3)
    torque = _array(b["torque"], "body.torque")
    _length(torque, "body.torque", 3)
    if not _finite(force):
        raise _not_finite("body.force", force)
    if not _finite(torque):
        raise _not_finite("body.torque", torque)
    return Wrench(site, force, torque)


_NV_FIELDS = ("names", "values")
_NV_KEYS = frozenset(_NV_FIELDS)


def _dec_named_vector(b: dict) -> NamedVector:
    if b.keys() != _NV_KEYS:
        raise _keys_error(b, "NamedVector", _NV_FIELDS)
    names = b["names"]
    if type(names) is not tuple:  # use_list=False: msgpack arrays arrive as tuples
        raise DecodeError("body.names", f"expected array of str, got {_got(names)}")
    for i, name in enumerate(names):
        if type(name) is not str or not name:
            raise DecodeError(f"body.names[{i}]", f"expected non-empty str, got {_got(name)}")
    if len(set(names)) != len(names):
        seen: set[str] = set()
        for i, name in enumerate(names):
            if name in seen:
                raise DecodeError(f"body.names[{i}]", f"expected unique names, {name!r} repeats")
            seen.add(name)
    values = _array(b["values"], "body.values")
    _length(values, "body.values", len(names), " (same as names)")
    return NamedVector(names, values)


_MX_FIELDS = ("rows", "cols", "values")
_MX_KEYS = frozenset(_MX_FIELDS)


def _dec_matrix(b: dict) -> Matrix:
    if b.keys() != _MX_KEYS:
        raise _keys_error(b, "Matrix", _MX_FIELDS)
    rows = _int(b["rows"], "body.rows", minimum=0)
    cols = _int(b["cols"], "body.cols", minimum=1)
    values = _array(b["values"], "body.values")
    _length(values, "body.values", rows * cols, " (rows x cols)")
    if not _finite(values):
        raise _not_finite("body.values", values)
    return Matrix(rows, cols, values)


_PR_FIELDS = ("rows", "outputs", "mean", "variance")
_PR_KEYS = frozenset(_PR_FIELDS)


def _dec_prediction(b: dict) -> Prediction:
    if b.keys() != _PR_KEYS:
        raise _keys_error(b, "Prediction", _PR_FIELDS)
    rows = _int(b["rows"], "body.rows", minimum=0)
    outputs = _int(b["outputs"], "body.outputs", minimum=1)
    mean = _array(b["mean"], "body.mean")
    variance = _array(b["variance"], "body.variance")
    _length(mean, "body.mean", rows * outputs, " (rows x outputs)")
    _length(variance, "body.variance", rows * outputs, " (rows x outputs)")
    for name, a in (("body.mean", mean), ("body.variance", variance)):
        if not _finite(a):
            raise _not_finite(name, a)
    return Prediction(rows, outputs, mean, variance)


_HELLO_FIELDS = ("participant", "pid", "host", "ready", "versions")
_HELLO_KEYS = frozenset(_HELLO_FIELDS)


def _dec_hello(b: dict) -> Hello:
    if b.keys() != _HELLO_KEYS:
        raise _keys_error(b, "Hello", _HELLO_FIELDS)
    versions = _map(b["versions"], "body.versions")
    for key, value in versions.items():
        if type(value) is not str:
            raise DecodeError(f"body.versions[{key!r}]", f"expected str, got {_got(value)}")
    return Hello(
        _str(b["participant"], "body.participant"),
        _int(b["pid"], "body.pid"),
        _str(b["host"], "body.host"),
        _bool(b["ready"], "body.ready"),
        versions,
    )


_CONF_FIELDS = ("run_id", "participant", "experiment_toml")
_CONF_KEYS = frozenset(_CONF_FIELDS)


def _dec_configure(b: dict) -> Configure:
    if b.keys() != _CONF_KEYS:
        raise _keys_error(b, "Configure", _CONF_FIELDS)
    return Configure(
        _str(b["run_id"], "body.run_id"),
        _str(b["participant"], "body.participant"),
        _str(b["experiment_toml"], "body.experiment_toml"),
    )


_GRANT_KEYS = frozenset(("until",))


def _dec_grant(b: dict) -> Grant:
    if b.keys() != _GRANT_KEYS:
        raise _keys_error(b, "Grant", ("until",))
    return Grant(_int(b["until"], "body.until", 0))


_SD_FIELDS = ("participant", "k", "final", "records", "stats")
_SD_KEYS = frozenset(_SD_FIELDS)


def _dec_step_done(b: dict) -> StepDone:
    if b.keys() != _SD_KEYS:
        raise _keys_error(b, "StepDone", _SD_FIELDS)
    participant = _str(b["participant"], "body.participant")
    k = _int(b["k"], "body.k", -1)
    final = _bool(b["final"], "body.final")
    records = b["records"]
    if type(records) is not tuple:
        raise DecodeError("body.records", f"expected array, got {_got(records)}")
    for i, rec in enumerate(records):
        if type(rec) is not tuple or len(rec) != 3:
            raise DecodeError(
                f"body.records[{i}]", f"expected [channel, step, data], got {_got(rec)}"
            )
        channel, step, data = rec
        _str(channel, f"body.records[{i}].channel")
        _int(step, f"body.records[{i}].step")
        if type(data) is not bytes:
            raise DecodeError(f"body.records[{i}].data", f"expected bytes, got {_got(data)}")
    stats = _map(b["stats"], "body.stats")
    for key, value in stats.items():
        if type(value) is not float:
            raise DecodeError(f"body.stats[{key!r}]", f"expected float, got {_got(value)}")
        if not _isfinite(value):
            raise DecodeError(f"body.stats[{key!r}]", f"expected finite float, got {value!r}")
    return StepDone(participant, k, final, records, stats)


_ABORT_FIELDS = ("reason", "participant", "step")
_ABORT_KEYS = frozenset(_ABORT_FIELDS)


def _dec_abort(b: dict) -> Abort:
    if b.keys() != _ABORT_KEYS:
        raise _keys_error(b, "Abort", _ABORT_FIELDS)
    return Abort(
        _str(b["reason"], "body.reason"),
        _str(b["participant"], "body.participant"),
        _int(b["step"], "body.step"),
    )


_STATUS_FIELDS = ("participant", "step", "last_done", "phase", "waiting_on")
_STATUS_KEYS = frozenset(_STATUS_FIELDS)


def _dec_status(b: dict) -> Status:
    if b.keys() != _STATUS_KEYS:
        raise _keys_error(b, "Status", _STATUS_FIELDS)
    return Status(
        _str(b["participant"], "body.participant"),
        _int(b["step"], "body.step"),
        _int(b["last_done"], "body.last_done"),
        _str(b["phase"], "body.phase"),
        _str(b["waiting_on"], "body.waiting_on"),
    )


_PROBE_KEYS = frozenset(("nonce",))


def _dec_probe(b: dict) -> Probe:
    if b.keys() != _PROBE_KEYS:
        raise _keys_error(b, "Probe", ("nonce",))
    return Probe(_int(b["nonce"], "body.nonce"))


_DECODERS: dict[str, Callable[[dict], object]] = {
    "JointState": _dec_joint_state,
    "JointCommand": _dec_joint_command,
    "Wrench": _dec_wrench,
    "NamedVector": _dec_named_vector,
    "Matrix": _dec_matrix,
    "Prediction": _dec_prediction,
    "Hello": _dec_hello,
    "Configure": _dec_configure,
    "Grant": _dec_grant,
    "StepDone": _dec_step_done,
    "Abort": _dec_abort,
    "Status": _dec_status,
    "Probe": _dec_probe,
}


def _decode(data: bytes, expected: type | None) -> Envelope:
    try:
        obj = _unpackb(data, raw=False, strict_map_key=True, use_list=False, ext_hook=_EXT_HOOK)
    except Exception as exc:
        # msgpack raises a zoo of types (ExtraData, FormatError, StackError, ValueError,
        # TypeError, UnicodeDecodeError, OverflowError, ...); callers get exactly one. Length
        # limits are left at unpackb's defaults, which bound every length by len(data), so a
        # hostile header cannot make it allocate more than the input size.
        raise DecodeError("<bytes>", f"not valid msgpack: {type(exc).__name__}: {exc}") from exc
    if type(obj) is not dict:
        raise DecodeError("<bytes>", f"expected a msgpack map at top level, got {_got(obj)}")
    get = obj.get
    v = get("v")
    t = get("t")
    run = get("run")
    src = get("src")
    port = get("port")
    k = get("k")
    b = get("b")
    # t may be an unhashable value (a map), so check its type before the table lookup
    dec = _DECODERS.get(t) if type(t) is str else None
    if (
        dec is None
        or len(obj) != 7
        or type(v) is not int
        or not MIN_SCHEMA_VERSION <= v <= SCHEMA_VERSION
        or type(run) is not str
        or type(src) is not str
        or type(port) is not str
        or type(k) is not int
        or k < -1
        or type(b) is not dict
    ):
        raise _header_error(obj)
    if expected is not None and PAYLOAD_TYPES[t] is not expected:
        raise DecodeError(
            "t",
            f"expected {expected.__name__}, got {t}",
            {"v": v, "t": t, "run": run, "src": src, "port": port, "k": k},
        )
    try:
        body = dec(b)
    except DecodeError as err:
        err.header = {"v": v, "t": t, "run": run, "src": src, "port": port, "k": k}
        raise
    except Exception as exc:
        # Defence in depth: a validator oversight must still reach callers as DecodeError.
        raise DecodeError(
            "body",
            f"could not be decoded: {type(exc).__name__}: {exc}",
            {"v": v, "t": t, "run": run, "src": src, "port": port, "k": k},
        ) from exc
    return _make_envelope(run, src, port, k, body)


def decode(data: bytes) -> Envelope:
    """Decode and validate one message; raises only DecodeError, whatever the input."""
    return _decode(data, None)


def decode_as(data: bytes, expected: type) -> Envelope:
    """Like decode, but also DecodeError(field="t") when the body is not an ``expected``."""
    if expected not in _SPECS:
        raise TypeError(f"{expected!r} is not a cosim payload type")
    return _decode(data, expected)


# --------------------------------------------------------------------------------------------
# JSON view (recorder, MCAP channel schemas)

# Per type: (field, kind, extra JSON-Schema keywords). Shared by to_jsonable and json_schema so
# the two cannot drift apart.
_SPECS: dict[type, tuple[tuple[str, str, dict], ...]] = {
    JointState: (
        ("q", "array", {"minItems": 1}),
        ("dq", "array", {"minItems": 1}),
        ("tau", "array", {"minItems": 1}),
        ("ee_pos", "array", {"minItems": 3, "maxItems": 3}),
    ),
    JointCommand: (
        ("mode", "str", {"enum": list(_JC_MODES)}),
        ("u", "array_nan", {"minItems": 1}),
    ),
    Wrench: (
        ("site", "str", {"minLength": 1}),
        ("force", "array", {"minItems": 3, "maxItems": 3}),
        ("torque", "array", {"minItems": 3, "maxItems": 3}),
    ),
    NamedVector: (
        ("names", "names", {}),
        ("values", "array_nan", {}),
    ),
    Matrix: (
        ("rows", "int", {"minimum": 0}),
        ("cols", "int", {"minimum": 1}),
        ("values", "array", {}),
    ),
    Prediction: (
        ("rows", "int", {"minimum": 0}),
        ("outputs", "int", {"minimum": 1}),
        ("mean", "array", {}),
        ("variance", "array", {}),
    ),
    Hello: (
        ("participant", "str", {}),
        ("pid", "int", {}),
        ("host", "str", {}),
        ("ready", "bool", {}),
        ("versions", "str_map", {}),
    ),
    Configure: (
        ("run_id", "str", {}),
        ("participant", "str", {}),
        ("experiment_toml", "str", {}),
    ),
    Grant: (("until", "int", {"minimum": 0}),),
    StepDone: (
        ("participant", "str", {}),
        ("k", "int", {"minimum": -1}),
        ("final", "bool", {}),
        ("records", "records", {}),
        ("stats", "float_map", {}),
    ),
    Abort: (
        ("reason", "str", {}),
        ("participant", "str", {}),
        ("step", "int", {}),
    ),
    Status: (
        ("participant", "str", {}),
        ("step", "int", {}),
        ("last_done", "int", {}),
        ("phase", "str", {}),
        ("waiting_on", "str", {}),
    ),
    Probe: (("nonce", "int", {}),),
}


def _j_array(x: object) -> list:
    # tolist() yields Python floats, whose JSON repr round-trips float64 exactly
    return np.asarray(x, dtype=np.float64).ravel().tolist()


def _j_records(x: object) -> list:
    # raw record bytes have no JSON form; base64 is what JSON Schema's contentEncoding names
    return [
        [str(ch), _index(step), base64.b64encode(bytes(data)).decode("ascii")]
        for ch, step, data in x
    ]


_JSONERS: dict[str, Callable[[object], object]] = {
    "array": _j_array,
    "array_nan": _j_array,
    "str": str,
    "int": _index,
    "bool": bool,
    "names": lambda x: [str(n) for n in x],
    "str_map": lambda x: {str(key): str(value) for key, value in x.items()},
    "float_map": lambda x: {str(key): float(value) for key, value in x.items()},
    "records": _j_records,
}


def to_jsonable(body: object) -> dict:
    """Plain dict (lists, str, int, float, bool) of a payload's fields, for JSON recording.

    Arrays become lists of float; record bytes become base64 strings. Non-finite floats (allowed
    in JointCommand.u and NamedVector.values) stay float and need json's allow_nan.
    """
    spec = _SPECS.get(type(body))
    if spec is None:
        raise TypeError(f"not a cosim payload type: {type(body).__name__}")
    return {name: _JSONERS[kind](getattr(body, name)) for name, kind, _ in spec}


_NUMBER_ARRAY = {"type": "array", "items": {"type": "number"}}
_KIND_SCHEMAS: dict[str, dict] = {
    "array": _NUMBER_ARRAY,
    "array_nan": {
        **_NUMBER_ARRAY,
        "description": "float64 values; non-finite values are written as NaN/Infinity",
    },
    "str": {"type": "string"},
    "int": {"type": "integer"},
    "bool": {"type": "boolean"},
    "names": {"type": "array", "items": {"type": "string", "minLength": 1}, "uniqueItems": True},
    "str_map": {"type": "object", "additionalProperties": {"type": "string"}},
    "float_map": {"type": "object", "additionalProperties": {"type": "number"}},
    "records": {
        "type": "array",
        "items": {
            "type": "array",
            "prefixItems": [
                {"type": "string", "description": "channel"},
                {"type": "integer", "description": "step"},
                {"type": "string", "contentEncoding": "base64", "description": "raw bytes"},
            ],
            "items": False,
            "minItems": 3,
        },
    },
}


def json_schema(cls: type) -> dict:
    """JSON Schema (draft 2020-12) of ``to_jsonable`` output for a payload class (or instance)."""
    if not isinstance(cls, type):
        cls = type(cls)
    spec = _SPECS.get(cls)
    if spec is None:
        raise TypeError(f"not a cosim payload type: {cls!r}")
    # Built fresh on every call so callers may mutate the result freely.
    properties = {}
    for name, kind, extra in spec:
        prop = copy.deepcopy(_KIND_SCHEMAS[kind])
        prop.update(extra)
        properties[name] = prop
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": cls.__name__,
        "description": (cls.__doc__ or cls.__name__).strip(),
        "type": "object",
        "properties": properties,
        "required": [name for name, _, _ in spec],
        "additionalProperties": False,
    }
