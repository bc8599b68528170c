"""msgpack wire codec: versioned envelope, and per-type code generated from the field tables."""

from __future__ import annotations

import linecache
import math
import operator
import sys
import threading
from collections.abc import Callable
from functools import partial

import msgpack
import numpy as np
import orjson

from .fields import (
    ARRAY_EXT_CODE,
    F8,
    DecodeError,
    Floats,
    Kind,
    Names,
    finite,
    not_finite,
    wire_fields,
)
from .fields import got as _got
from .types import PAYLOAD_TYPES, Envelope

__all__ = [
    "ARRAY_EXT_CODE",
    "MIN_SCHEMA_VERSION",
    "SCHEMA_VERSION",
    "DecodeError",
    "decode",
    "decode_as",
    "encode",
    "json_schema",
    "to_json_bytes",
    "to_jsonable",
]

SCHEMA_VERSION: int = 1  # current version written into every message
MIN_SCHEMA_VERSION: int = 1  # oldest version this build still reads

_ENVELOPE_KEYS = ("v", "t", "run", "src", "port", "k", "b")
_ENVELOPE_KEY_SET = frozenset(_ENVELOPE_KEYS)
_TABLES: dict[type, tuple[tuple[str, Kind], ...]] = {
    cls: wire_fields(cls) for cls in PAYLOAD_TYPES.values()
}
_index = operator.index

# ext_hook=slice: msgpack calls ext_hook(code, data) for every ext value, and a Python hook
# function costs ~0.3 us per array, most of the decode budget. The C builtin slice(code, data)
# just stores both (start=code, stop=data), so the generated decoders turn the bytes into arrays
# themselves. unpackb never yields a slice for anything else, so "slice" means "an ext value".
_EXT_HOOK = slice

if sys.byteorder == "little":
    # frombuffer over the immutable bytes object gives a read-only array without a copy
    _f64 = np.frombuffer
else:  # pragma: no cover - no big-endian CI host

    def _f64(data: bytes, dtype: np.dtype) -> np.ndarray:
        # convert to native float64 so callers always see dtype == np.float64
        out = np.frombuffer(data, dtype).astype(np.float64)
        out.flags.writeable = False
        return out


# --------------------------------------------------------------------------------------------
# per-type encoders and decoders, generated from the field tables
#
# Generated source (as dataclasses does for __init__) rather than a loop over the table: the
# JointState/JointCommand path runs at 1 kHz per link, and a straight-line function with every
# cheap check inlined is as fast as the hand-written codec was; a generic loop calling one
# closure per field costs ~10% more. Each function is tiny and its source is kept in linecache,
# so tracebacks and inspect.getsource show it.


def _compile(name: str, lines: list[str], namespace: dict) -> Callable:
    source = "\n".join(lines) + "\n"
    filename = f"<cosim.messages {name}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102 - our own generated source
    return namespace[name]


def _make_encoder(cls: type, table: tuple[tuple[str, Kind], ...]) -> Callable[[object], dict]:
    namespace: dict = {}
    items = []
    for name, kind in table:
        if kind.pack is None:
            items.append(f"{name!r}: m.{name}")
        else:
            namespace[f"_pack_{name}"] = kind.pack
            items.append(f"{name!r}: _pack_{name}(m.{name})")
    fn = f"encode_{cls.__name__}"
    return _compile(fn, [f"def {fn}(m):", f"    return {{{', '.join(items)}}}"], namespace)


def _keys_error(b: dict, type_name: str, fields: tuple[str, ...]) -> DecodeError:
    for name in fields:
        if name not in b:
            return DecodeError(f"body.{name}", "missing")
    unknown = sorted((key for key in b if key not in fields), key=repr)
    return DecodeError(
        f"body.{unknown[0]}",
        f"unknown field(s) {', '.join(map(repr, unknown))}; {type_name} has {', '.join(fields)}",
    )


def _length_error(field: str, why: str, nbytes: int, expected: int) -> DecodeError:
    return DecodeError(field, f"expected length {expected}{why}, got {nbytes >> 3}")


def _min_length_error(field: str, minimum: int, nbytes: int) -> DecodeError:
    return DecodeError(field, f"expected length >= {minimum}, got {nbytes >> 3}")


def _check_finite(fields: tuple[str, ...], *arrays: np.ndarray) -> None:
    """Raise for the first array holding a non-finite value (a non-finite sum of them may
    also be overflow of huge finite values, then nothing is raised)."""
    for field, a in zip(fields, arrays, strict=True):
        if not finite(a):
            raise not_finite(field, a)


def _length_rule(name: str, kind: Floats, table: dict[str, Kind]) -> tuple[str, str] | None:
    """(condition that the length is wrong, the error to raise) for one array field.

    ``n_<name>`` is the array's byte length, bound by the inline check: comparing byte counts
    saves a len() per array on the hot path.
    """
    n = f"n_{name}"
    if kind.length is not None:
        expected = str(kind.length)
    elif kind.same_len:
        other = kind.same_len
        if type(table[other]) is Floats:
            return f"{n} != n_{other}", f"_len_{name}({n}, n_{other} >> 3)"
        expected = f"len(f_{other})"
    elif kind.shape:
        expected = f"f_{kind.shape[0]} * f_{kind.shape[1]}"
    elif kind.min_len:
        return f"{n} < {8 * kind.min_len}", f"_min_{name}({n})"
    else:
        return None
    return f"{n} != {expected} << 3", f"_len_{name}({n}, {expected})"


def _make_decoder(cls: type, table: tuple[tuple[str, Kind], ...]) -> Callable[[dict], object]:
    names = tuple(name for name, _ in table)
    namespace: dict = {
        "_slice": slice,
        "_f64": _f64,
        "_F8": F8,
        "_new": object.__new__,
        "_cls": cls,
        "_keys_error": partial(_keys_error, type_name=cls.__name__, fields=names),
    }
    fn = f"decode_{cls.__name__}"
    # Exactly the declared keys: as many keys as fields and each field found. Cheaper than
    # comparing b.keys() with a set, and the slow _keys_error names the culprit.
    lines = [
        f"def {fn}(b):",
        f"    if len(b) != {len(names)}:",
        "        raise _keys_error(b)",
        "    try:",
        f"        {', '.join(f'f_{n}' for n in names)} = {', '.join(f'b[{n!r}]' for n in names)}",
        "    except KeyError:",
        "        raise _keys_error(b) from None",
    ]
    finite_fields = []
    for name, kind in table:
        field, v = f"body.{name}", f"f_{name}"
        if kind.inline is None:
            namespace[f"_check_{name}"] = partial(kind.check, field)
            lines.append(f"    {v} = _check_{name}({v})")
            continue
        namespace[f"_bad_{name}"] = partial(kind.error, field)
        inline = kind.inline.format(v=v, n=f"n_{name}")
        lines += [f"    if not ({inline}):", f"        raise _bad_{name}({v})"]
        if type(kind) is Floats:
            lines.append(f"    {v} = {kind.value.format(v=v)}")
            why = (f" (same as {kind.same_len})" if kind.same_len
                   else f" ({kind.shape[0]} x {kind.shape[1]})" if kind.shape else "")
            namespace[f"_len_{name}"] = partial(_length_error, field, why)
            namespace[f"_min_{name}"] = partial(_min_length_error, field, kind.min_len)
            rule = _length_rule(name, kind, dict(table))
            if rule:
                lines += [f"    if {rule[0]}:", f"        raise {rule[1]}"]
            if kind.finite:
                finite_fields.append(name)
    # Finiteness last, once every array is known to exist. Short arrays are checked together:
    # a finite sum proves every element finite (NaN/inf propagate) in one C-level pass, far
    # cheaper than numpy calls, so the common valid case pays once. Long ones go to numpy; the
    # arrays of one message have related lengths, so the first one's length decides.
    if finite_fields:
        arrays = ", ".join(f"f_{name}" for name in finite_fields)
        listed = " + ".join(f"f_{name}.tolist()" for name in finite_fields)
        namespace.update(_isfinite=math.isfinite, _check_finite=partial(
            _check_finite, tuple(f"body.{name}" for name in finite_fields)))
        lines += [
            f"    if n_{finite_fields[0]} > 512 or not _isfinite(sum({listed})):",
            f"        _check_finite({arrays})",
        ]
    # A frozen dataclass __init__ goes through object.__setattr__ per field (~0.15 us each);
    # setting the slot descriptors directly halves that (no __post_init__, see fields.message).
    lines.append("    m = _new(_cls)")
    for name in names:
        namespace[f"_set_{name}"] = cls.__dict__[name].__set__
        lines.append(f"    _set_{name}(m, f_{name})")
    lines.append("    return m")
    return _compile(fn, lines, namespace)


_ENCODERS: dict[type, tuple[str, Callable[[object], dict]]] = {
    cls: (cls.__name__, _make_encoder(cls, table)) for cls, table in _TABLES.items()
}
_DECODERS: dict[str, Callable[[dict], object]] = {
    cls.__name__: _make_decoder(cls, table) for cls, table in _TABLES.items()
}


# --------------------------------------------------------------------------------------------
# encoding

# One Packer per thread: reusing a Packer saves ~30% over packb, but a Packer is not safe to
# share between threads (transport callbacks may encode concurrently).
_local = threading.local()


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
    try:
        pack = _local.pack
    except AttributeError:
        pack = _local.pack = msgpack.Packer().pack
    return pack(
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

_unpackb = msgpack.unpackb
_new = object.__new__
_set_run, _set_src, _set_port, _set_k, _set_body = (
    Envelope.__dict__[name].__set__ for name in ("run", "src", "port", "k", "body")
)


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
    # Built like the generated bodies (slot setters, no __init__); inline, one call less.
    env = _new(Envelope)
    _set_run(env, run)
    _set_src(env, src)
    _set_port(env, port)
    _set_k(env, k)
    _set_body(env, body)
    return env


def decode(data: bytes) -> Envelope:
    """Decode and validate one message; raises only DecodeError, whatever the input."""
    return _decode(data, None)


def decode_as(data: bytes, expected: type) -> Envelope:
    """Like decode, but also DecodeError(field="t") when the body is not an ``expected``."""
    if expected not in _TABLES:
        raise TypeError(f"{expected!r} is not a cosim payload type")
    return _decode(data, expected)


# --------------------------------------------------------------------------------------------
# JSON view (recorder, MCAP channel schemas)


def to_jsonable(body: object) -> dict:
    """Plain dict (lists, str, int, float, bool) of a payload's fields, for JSON recording.

    Arrays become lists of float; record bytes become base64 strings. Non-finite floats (allowed
    in JointCommand.u and NamedVector.values) stay float and need json's allow_nan; the
    recorder writes them as null, which their schema allows.
    """
    table = _TABLES.get(type(body))
    if table is None:
        raise TypeError(f"not a cosim payload type: {type(body).__name__}")
    return {name: kind.to_json(getattr(body, name)) for name, kind in table}


def _json_names(x: object) -> object:
    # orjson writes a tuple as an array; decoded names are always a tuple of str
    return x if type(x) is tuple else [str(n) for n in x]


def _make_json_writer(cls: type, table: tuple[tuple[str, Kind], ...]) -> Callable:
    namespace: dict = {"_dumps": orjson.dumps}
    items = []
    for name, kind in table:
        namespace[f"_json_{name}"] = _json_names if isinstance(kind, Names) else kind.to_json
        items.append(f"{name!r}: _json_{name}(m.{name})")
    items.append("'k': k")
    fn = f"json_{cls.__name__}"
    return _compile(fn, [f"def {fn}(m, k):", f"    return _dumps({{{', '.join(items)}}})"],
                    namespace)


_JSON_WRITERS: dict[type, Callable[[object, int], bytes]] = {
    cls: _make_json_writer(cls, table) for cls, table in _TABLES.items()
}


def to_json_bytes(body: object, k: int) -> bytes:
    """The JSON text of ``to_jsonable(body)`` with ``"k": k`` added, as compact UTF-8 bytes.

    Finite floats are written with the shortest text that reads back bit-exactly;
    non-finite ones as null (JSON has no NaN), which their schema allows.
    """
    writer = _JSON_WRITERS.get(type(body))
    if writer is None:
        raise TypeError(f"not a cosim payload type: {type(body).__name__}")
    return writer(body, k)


def json_schema(cls: type) -> dict:
    """JSON Schema (draft 2020-12) of ``to_jsonable`` output for a payload class (or instance)."""
    if not isinstance(cls, type):
        cls = type(cls)
    table = _TABLES.get(cls)
    if table is None:
        raise TypeError(f"not a cosim payload type: {cls!r}")
    # Built fresh on every call so callers may mutate the result freely.
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": cls.__name__,
        "description": (cls.__doc__ or cls.__name__).strip(),
        "type": "object",
        "properties": {name: kind.schema() for name, kind in table},
        "required": [name for name, _ in table],
        "additionalProperties": False,
    }
