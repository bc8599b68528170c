"""Field kinds of the wire types: how a field is packed, validated, shown as JSON, schema'd."""

from __future__ import annotations

import base64
import dataclasses
import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from cosim.messages.errors import ParticipantError

ARRAY_EXT_CODE: int = 1  # msgpack ExtType code: raw little-endian float64 bytes

# Little-endian on the wire whatever the host; on little-endian hosts this equals float64 so
# np.asarray does not copy.
F8 = np.dtype("<f8")
_asarray = np.asarray
_ExtType = msgpack.ExtType
_tuple_new = tuple.__new__
_index = operator.index
_isfinite = math.isfinite
_np_isfinite = np.isfinite
_slice = slice


class DecodeError(ParticipantError, ValueError):
    """The one typed error decode raises; ``str(err) == f"{field}: {reason}"``.

    A participant error: whoever sent the message must act (the receiver only refuses it).
    """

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


def got(x: object) -> str:
    """Describe a decoded msgpack value for error messages."""
    if x is None:
        return "nil"
    if type(x) is _slice:  # an ext value, see codec's ext_hook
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


# ---- finiteness ------------------------------------------------------------------------------


def finite_list(values: list[float]) -> bool:
    # A finite sum proves every element finite (NaN/inf propagate) in one C-level pass, far
    # cheaper than a numpy ufunc call on short arrays. A non-finite sum may also be overflow of
    # huge finite values, so only then pay for the element-wise check.
    return _isfinite(sum(values)) or all(map(_isfinite, values))


def finite(a: np.ndarray) -> bool:
    if len(a) <= 256:
        return finite_list(a.tolist())
    return bool(_np_isfinite(a).all())


def not_finite(field: str, a: np.ndarray) -> DecodeError:
    idx = int(np.flatnonzero(~np.isfinite(a))[0])
    return DecodeError(field, f"expected finite values, got {a[idx]!r} at index {idx}")


# ---- kinds ------------------------------------------------------------------------------------
# A kind with an ``inline`` condition (on the raw value {v}) is checked by that expression in
# the generated decoder (no call on the hot path), and ``error`` only explains a failure; any
# other kind is decoded by calling ``check``. ``pack`` is None where msgpack takes the
# attribute as it is.


def _ext(values: object) -> msgpack.ExtType:
    # ExtType.__new__ re-checks code and data in Python (~250 ns per array); both are known good
    # here, so build the namedtuple directly. The dtype is passed positionally because the
    # keyword form is several times slower in numpy 2. tobytes() flattens in C order == ravel.
    return _tuple_new(_ExtType, (ARRAY_EXT_CODE, _asarray(values, F8).tobytes()))


_ndarray = np.ndarray
_F64 = np.dtype(np.float64)


def _j_floats(x: object) -> list:
    # tolist() yields Python floats, whose JSON repr round-trips float64 exactly. A decoded
    # field is already a 1-D float64 array: its tolist() alone (half the cost; the recorder
    # runs this for every array of every record).
    if type(x) is _ndarray and x.ndim == 1 and x.dtype == _F64:
        return x.tolist()
    return np.asarray(x, dtype=np.float64).ravel().tolist()


@dataclass(frozen=True)
class Floats:
    """1-D float64 array (msgpack ext code 1) with length and finiteness rules."""

    finite: bool = True
    min_len: int = 0
    length: int | None = None
    same_len: str | None = None  # an earlier field whose length this one has
    shape: tuple[str, str] | None = None  # two earlier int fields whose product is the length

    pack = staticmethod(_ext)
    to_json = staticmethod(_j_floats)
    # binds {n} to the byte length, which the generated length rules then compare
    inline = "type({v}) is _slice and {v}.start == 1 and not ({n} := len({v}.stop)) & 7"
    value = "_f64({v}.stop, _F8)"

    def error(self, field: str, x: object) -> DecodeError:
        return DecodeError(field, f"expected float64 array (ext code 1), got {got(x)}")

    def schema(self) -> dict:
        out: dict = {"type": "array", "items": {"type": "number"}}
        notes = []
        if self.length is not None:
            out.update(minItems=self.length, maxItems=self.length)
        elif self.min_len:
            out["minItems"] = self.min_len
        if self.same_len:
            notes.append(f"as many values as {self.same_len}")
        if self.shape:
            notes.append(f"{self.shape[0]} x {self.shape[1]} values, row-major")
        if not self.finite:
            # the recorder writes non-finite values as null (JSON has no NaN or Infinity)
            out["items"] = {"type": ["number", "null"]}
            notes.append("float64 values; null stands for a non-finite value")
        if notes:
            out["description"] = "; ".join(notes)
        return out


def _int_error(field: str, x: object, minimum: int | None) -> DecodeError:
    if type(x) is not int:
        return DecodeError(field, f"expected int, got {got(x)}")
    return DecodeError(field, f"expected int >= {minimum}, got {x}")


@dataclass(frozen=True)
class Int:
    """An integer (never a bool), optionally bounded below."""

    minimum: int | None = None

    pack = staticmethod(_index)  # numpy integer scalars -> int
    to_json = staticmethod(_index)

    @property
    def inline(self) -> str:
        # type() rather than isinstance(): msgpack bools are Python bools, a subclass of int
        bound = "" if self.minimum is None else f" and {{v}} >= {self.minimum}"
        return "type({v}) is int" + bound

    def error(self, field: str, x: object) -> DecodeError:
        return _int_error(field, x, self.minimum)

    def schema(self) -> dict:
        out: dict = {"type": "integer"}
        if self.minimum is not None:
            out["minimum"] = self.minimum
        return out


@dataclass(frozen=True)
class Str:
    """A string, optionally non-empty."""

    nonempty: bool = False

    pack = None
    to_json = str

    @property
    def inline(self) -> str:
        return "type({v}) is str" + (" and {v}" if self.nonempty else "")

    def error(self, field: str, x: object) -> DecodeError:
        if type(x) is str:  # so it failed for being empty
            return DecodeError(field, "expected non-empty str, got ''")
        what = "non-empty str" if self.nonempty else "str"
        return DecodeError(field, f"expected {what}, got {got(x)}")

    def schema(self) -> dict:
        return {"type": "string", "minLength": 1} if self.nonempty else {"type": "string"}


@dataclass(frozen=True)
class OneOf:
    """One of a fixed set of strings."""

    values: tuple[str, ...]

    pack = None
    to_json = str

    @property
    def inline(self) -> str:
        return "type({v}) is str and {v} in " + repr(self.values)

    def error(self, field: str, x: object) -> DecodeError:
        quoted = [repr(v) for v in self.values]
        choices = " or ".join(filter(None, (", ".join(quoted[:-1]), quoted[-1])))
        return DecodeError(field, f"expected {choices}, got {got(x)}")

    def schema(self) -> dict:
        return {"type": "string", "enum": list(self.values)}


@dataclass(frozen=True)
class Bool:
    """True or false (never an int)."""

    pack = staticmethod(bool)  # numpy bools -> bool
    to_json = staticmethod(bool)
    inline = "type({v}) is bool"

    def error(self, field: str, x: object) -> DecodeError:
        return DecodeError(field, f"expected bool, got {got(x)}")

    def schema(self) -> dict:
        return {"type": "boolean"}


@dataclass(frozen=True)
class Names:
    """A tuple of unique non-empty strings."""

    pack = staticmethod(tuple)
    inline = None

    @staticmethod
    def to_json(x: object) -> list:
        return [str(n) for n in x]

    def check(self, field: str, names: object) -> tuple[str, ...]:
        if type(names) is not tuple:  # use_list=False: msgpack arrays arrive as tuples
            raise DecodeError(field, f"expected array of str, got {got(names)}")
        for i, name in enumerate(names):
            if type(name) is not str or not name:
                raise DecodeError(f"{field}[{i}]", f"expected non-empty str, got {got(name)}")
        if len(set(names)) != len(names):
            seen: set[str] = set()
            for i, name in enumerate(names):
                if name in seen:
                    raise DecodeError(f"{field}[{i}]", f"expected unique names, {name!r} repeats")
                seen.add(name)
        return names

    def schema(self) -> dict:
        return {"type": "array", "items": {"type": "string", "minLength": 1}, "uniqueItems": True}


def _map(field: str, x: object) -> dict:
    if type(x) is not dict:
        raise DecodeError(field, f"expected map, got {got(x)}")
    for key in x:
        if type(key) is not str:
            raise DecodeError(field, f"expected str keys, got {got(key)}")
    return x


@dataclass(frozen=True)
class StrMap:
    """A map of str to str."""

    pack = staticmethod(dict)  # any Mapping -> dict, which msgpack packs
    inline = None

    @staticmethod
    def to_json(x: Any) -> dict:
        return {str(key): str(value) for key, value in x.items()}

    def check(self, field: str, x: object) -> dict:
        for key, value in _map(field, x).items():
            if type(value) is not str:
                raise DecodeError(f"{field}[{key!r}]", f"expected str, got {got(value)}")
        return x

    def schema(self) -> dict:
        return {"type": "object", "additionalProperties": {"type": "string"}}


@dataclass(frozen=True)
class FloatMap:
    """A map of str to finite float."""

    inline = None

    @staticmethod
    def pack(x: Any) -> dict:
        # float() so that ints and numpy scalars go out as msgpack float64
        return {name: float(value) for name, value in x.items()}

    @staticmethod
    def to_json(x: Any) -> dict:
        return {str(key): float(value) for key, value in x.items()}

    def check(self, field: str, x: object) -> dict:
        for key, value in _map(field, x).items():
            if type(value) is not float:
                raise DecodeError(f"{field}[{key!r}]", f"expected float, got {got(value)}")
            if not _isfinite(value):
                raise DecodeError(f"{field}[{key!r}]", f"expected finite float, got {value!r}")
        return x

    def schema(self) -> dict:
        return {"type": "object", "additionalProperties": {"type": "number"}}


@dataclass(frozen=True)
class Records:
    """(channel, step, raw bytes) triples: recorded messages travelling in a batch."""

    inline = None

    @staticmethod
    def pack(x: Any) -> list:
        # bytes() normalises bytearray/memoryview so the receiver always sees msgpack bin
        return [(ch, _index(step), bytes(data)) for ch, step, data in x]

    @staticmethod
    def to_json(x: Any) -> list:
        # raw record bytes have no JSON form; base64 is what JSON Schema's contentEncoding names
        return [[str(ch), _index(step), base64.b64encode(bytes(data)).decode("ascii")]
                for ch, step, data in x]

    def check(self, field: str, records: object) -> tuple:
        if type(records) is not tuple:
            raise DecodeError(field, f"expected array, got {got(records)}")
        for i, rec in enumerate(records):
            if type(rec) is not tuple or len(rec) != 3:
                raise DecodeError(
                    f"{field}[{i}]", f"expected [channel, step, data], got {got(rec)}"
                )
            channel, step, data = rec
            if type(channel) is not str:
                raise DecodeError(f"{field}[{i}].channel", f"expected str, got {got(channel)}")
            if type(step) is not int:
                raise DecodeError(f"{field}[{i}].step", f"expected int, got {got(step)}")
            if type(data) is not bytes:
                raise DecodeError(f"{field}[{i}].data", f"expected bytes, got {got(data)}")
        return records

    def schema(self) -> dict:
        return {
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
        }


Kind = Floats | Int | Str | OneOf | Bool | Names | StrMap | FloatMap | Records


# ---- declaring a wire type ----------------------------------------------------------------------


def wire(kind: Kind) -> Any:
    """Declare a dataclass field's wire kind: ``q: np.ndarray = wire(Floats(min_len=1))``."""
    return dataclasses.field(metadata={"wire": kind})


def wire_fields(cls: type) -> tuple[tuple[str, Kind], ...]:
    """The (name, kind) table of a wire type, in declaration (= wire) order."""
    return cls.__wire_fields__


def _bits(x: object) -> bytes:
    # Comparing raw bytes makes equality bit-exact: NaN == NaN (same payload), -0.0 != 0.0.
    return np.asarray(x, dtype=np.float64).ravel().tobytes()


def _bit_exact_eq(table: tuple[tuple[str, Kind], ...]) -> Callable[[object, object], bool]:
    arrays = tuple(name for name, kind in table if type(kind) is Floats)
    names = tuple(name for name, kind in table if type(kind) is Names)  # a list equals a tuple
    plain = tuple(name for name, _ in table if name not in arrays and name not in names)

    def __eq__(self: object, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (
            all(getattr(self, n) == getattr(other, n) for n in plain)
            and all(tuple(getattr(self, n)) == tuple(getattr(other, n)) for n in names)
            and all(_bits(getattr(self, n)) == _bits(getattr(other, n)) for n in arrays)
        )

    return __eq__


def message(cls: type) -> type:
    """Class decorator over a frozen, slotted dataclass whose every field is declared ``wire``.

    Array-carrying types are declared eq=False: the generated __eq__ would compare ndarrays
    with ``==`` ("truth value of an array is ambiguous"); they get a bit-exact one instead,
    and stay unhashable, which is right for objects holding arrays.
    """
    table = []
    for f in dataclasses.fields(cls):
        if "wire" not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name} has no wire(...) declaration")
        table.append((f.name, f.metadata["wire"]))
    # the decoders build instances without __init__, which would skip a __post_init__
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: wire types cannot have __post_init__")
    cls.__wire_fields__ = tuple(table)
    if not cls.__dataclass_params__.eq:
        cls.__eq__ = _bit_exact_eq(cls.__wire_fields__)
        cls.__hash__ = None
    return cls
