"""Payload dataclasses for every cosim wire message, plus the read-only float64 array helper."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fields import Bool, FloatMap, Floats, Int, Names, OneOf, Records, Str, StrMap, message, wire

__all__ = [
    "PAYLOAD_TYPES",
    "Envelope",
    "Abort",
    "Status",
    "Configure",
    "Event",
    "Grant",
    "Hello",
    "JointCommand",
    "JointState",
    "NamedVector",
    "Matrix",
    "Pace",
    "Prediction",
    "Probe",
    "StepDone",
    "StepLags",
    "Wrench",
    "array",
]


def array(values: object) -> np.ndarray:
    """Return a read-only 1-D float64 copy of ``values``."""
    # np.array always copies, so freezing the result can never freeze the caller's buffer.
    out = np.array(values, dtype=np.float64).ravel()
    out.flags.writeable = False
    return out


# Each type is declared once here: its dataclass fields carry their wire kind, and the codec
# derives encoder, validating decoder, JSON view and JSON schema from that table. Types with
# float64 arrays are eq=False and get a bit-exact __eq__ from @message.


@message
@dataclass(frozen=True, slots=True, eq=False)
class JointState:
    """Measured joint state: q, dq, tau (same length n >= 1) and end-effector position (3)."""

    q: np.ndarray = wire(Floats(min_len=1))
    dq: np.ndarray = wire(Floats(same_len="q"))
    tau: np.ndarray = wire(Floats(same_len="q"))
    ee_pos: np.ndarray = wire(Floats(length=3))


@message
@dataclass(frozen=True, slots=True, eq=False)
class JointCommand:
    """Actuator command; ``mode`` is "torque" or "voltage", ``u`` may hold non-finite values."""

    mode: str = wire(OneOf(("torque", "voltage")))
    # not finite-checked: the plant must see and count non-finite commands
    u: np.ndarray = wire(Floats(finite=False, min_len=1))


@message
@dataclass(frozen=True, slots=True, eq=False)
class Wrench:
    """External force and torque (3 each, finite) applied at a named site."""

    site: str = wire(Str(nonempty=True))
    force: np.ndarray = wire(Floats(length=3))
    torque: np.ndarray = wire(Floats(length=3))


@message
@dataclass(frozen=True, slots=True, eq=False)
class NamedVector:
    """Values labelled by unique non-empty names; NaN is allowed."""

    names: tuple[str, ...] = wire(Names())
    values: np.ndarray = wire(Floats(finite=False, same_len="names"))


@message
@dataclass(frozen=True, slots=True, eq=False)
class Matrix:
    """A row-major rows x cols matrix of finite float64 values (a batch of input points)."""

    rows: int = wire(Int(minimum=0))
    cols: int = wire(Int(minimum=1))
    values: np.ndarray = wire(Floats(shape=("rows", "cols")))

    def as_array(self) -> np.ndarray:
        return np.asarray(self.values).reshape(self.rows, self.cols)


@message
@dataclass(frozen=True, slots=True, eq=False)
class Prediction:
    """Predictive mean and variance of ``outputs`` quantities at ``rows`` points, row-major."""

    rows: int = wire(Int(minimum=0))
    outputs: int = wire(Int(minimum=1))
    mean: np.ndarray = wire(Floats(shape=("rows", "outputs")))
    variance: np.ndarray = wire(Floats(shape=("rows", "outputs")))


@message
@dataclass(frozen=True, slots=True)
class Hello:
    """A participant announcing itself to the orchestrator."""

    participant: str = wire(Str())
    pid: int = wire(Int())
    host: str = wire(Str())
    ready: bool = wire(Bool())
    versions: dict[str, str] = wire(StrMap())


@message
@dataclass(frozen=True, slots=True)
class Configure:
    """Orchestrator -> participant: run id and the experiment definition."""

    run_id: str = wire(Str())
    participant: str = wire(Str())
    experiment_toml: str = wire(Str())


@message
@dataclass(frozen=True, slots=True)
class Grant:
    """Participants may execute steps k < until."""

    until: int = wire(Int(minimum=0))


@message
@dataclass(frozen=True, slots=True)
class StepDone:
    """Participant -> orchestrator: last completed step (-1 = none), record batches, stats."""

    participant: str = wire(Str())
    k: int = wire(Int(minimum=-1))
    final: bool = wire(Bool())
    records: tuple[tuple[str, int, bytes], ...] = wire(Records())
    stats: dict[str, float] = wire(FloatMap())


@message
@dataclass(frozen=True, eq=False, slots=True)
class StepLags:
    """Participant -> orchestrator, real time: how late (s) it finished each of the steps
    ``first``, ``first`` + 1, ... against the step's end on the shared wall clock (negative:
    early); sent just before the StepDone that reports those steps."""

    participant: str = wire(Str())
    first: int = wire(Int(minimum=0))
    lags: np.ndarray = wire(Floats())


@message
@dataclass(frozen=True, slots=True)
class Pace:
    """Orchestrator -> participants, real time: step k starts at ``start_us`` / 1e6 + k * dt /
    realtime_factor on the wall clock (Unix time, microseconds); sent before the Grants until
    every participant has stepped, and before every re-sent Grant."""

    start_us: int = wire(Int(minimum=0))


@message
@dataclass(frozen=True, slots=True)
class Abort:
    """Stop the run; says who aborted, why and at which step."""

    reason: str = wire(Str())
    participant: str = wire(Str())
    step: int = wire(Int())


@message
@dataclass(frozen=True, slots=True)
class Event:
    """A scenario event as recorded: its index in [[events]], what it changed, and where."""

    index: int = wire(Int(minimum=0))
    target: str = wire(Str(nonempty=True))
    change: str = wire(Str())


@message
@dataclass(frozen=True, slots=True)
class Status:
    """Participant -> orchestrator, on request: where the step loop is right now.

    ``phase`` is one of starting, building, handshake, granted-wait, paced-wait (real time:
    before the wall-clock start of its next step), waiting (for an input;
    ``waiting_on`` names it as "producer.port@step"), running (inside its own code) or
    finished; ``step`` is the step being worked on and ``last_done`` the last completed.
    """

    participant: str = wire(Str())
    step: int = wire(Int())
    last_done: int = wire(Int())
    phase: str = wire(Str())
    waiting_on: str = wire(Str())


@message
@dataclass(frozen=True, slots=True)
class Probe:
    """Start-up handshake on data keys; the nonce ties an echo to its probe."""

    nonce: int = wire(Int())


# Every @message class above, in declaration order: the order error messages list them in.
PAYLOAD_TYPES: dict[str, type] = {
    name: obj for name, obj in list(globals().items()) if hasattr(obj, "__wire_fields__")
}


@dataclass(frozen=True, slots=True)
class Envelope:
    """A decoded message: header fields plus one payload instance as ``body``."""

    run: str  # run id
    src: str  # producer participant name ("orchestrator" for control from it)
    port: str  # producer port name ("" for control messages)
    k: int  # producer step (-1 when not tied to a step)
    body: object  # one of PAYLOAD_TYPES
