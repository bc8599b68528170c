"""Payload dataclasses for every cosim wire message, plus the read-only float64 array helper."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PAYLOAD_TYPES",
    "Envelope",
    "Abort",
    "Status",
    "Configure",
    "Grant",
    "Hello",
    "JointCommand",
    "JointState",
    "NamedVector",
    "Matrix",
    "Prediction",
    "Probe",
    "StepDone",
    "Wrench",
    "array",
]


def array(values: object) -> np.ndarray:
    """Return a read-only 1-D float64 copy of ``values``."""
    # np.array always copies, so freezing the result can never freeze the caller's buffer.
    out = np.array(values, dtype=np.float64).ravel()
    out.flags.writeable = False
    return out


def _bits(x: object) -> bytes:
    # Comparing raw bytes makes equality bit-exact: NaN == NaN (same payload), -0.0 != 0.0.
    return np.asarray(x, dtype=np.float64).ravel().tobytes()


def _bits_equal(a: object, b: object, arrays: tuple[str, ...], plain: tuple[str, ...]) -> bool:
    for name in plain:
        if getattr(a, name) != getattr(b, name):
            return False
    return all(_bits(getattr(a, name)) == _bits(getattr(b, name)) for name in arrays)


# Array-carrying types use eq=False plus a hand-written __eq__: the generated one would compare
# ndarrays with ``==`` and fail with "truth value of an array is ambiguous". Defining __eq__ makes
# them unhashable, which is right for objects holding arrays.


@dataclass(frozen=True, slots=True, eq=False)
class JointState:
    """Measured joint state: q, dq, tau (same length n >= 1) and end-effector position (3)."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    ee_pos: np.ndarray

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return _bits_equal(self, other, ("q", "dq", "tau", "ee_pos"), ())


@dataclass(frozen=True, slots=True, eq=False)
class JointCommand:
    """Actuator command; ``mode`` is "torque" or "voltage", ``u`` may hold non-finite values."""

    mode: str
    u: np.ndarray

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return _bits_equal(self, other, ("u",), ("mode",))


@dataclass(frozen=True, slots=True, eq=False)
class Wrench:
    """External force and torque (3 each, finite) applied at a named site."""

    site: str
    force: np.ndarray
    torque: np.ndarray

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return _bits_equal(self, other, ("force", "torque"), ("site",))


@dataclass(frozen=True, slots=True, eq=False)
class NamedVector:
    """Values labelled by unique non-empty names; NaN is allowed."""

    names: tuple[str, ...]
    values: np.ndarray

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return tuple(self.names) == tuple(other.names) and _bits(self.values) == _bits(other.values)


@dataclass(frozen=True, slots=True, eq=False)
class Matrix:
    """A row-major rows x cols matrix of finite float64 values (a batch of input points)."""

    rows: int
    cols: int
    values: np.ndarray

    def as_array(self) -> np.ndarray:
        return np.asarray(self.values).reshape(self.rows, self.cols)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (self.rows, self.cols) == (other.rows, other.cols) and \
            _bits(self.values) == _bits(other.values)


@dataclass(frozen=True, slots=True, eq=False)
class Prediction:
    """Predictive mean and variance of ``outputs`` quantities at ``rows`` points, row-major."""

    rows: int
    outputs: int
    mean: np.ndarray
    variance: np.ndarray

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (self.rows, self.outputs) == (other.rows, other.outputs) and \
            _bits(self.mean) == _bits(other.mean) and _bits(self.variance) == _bits(other.variance)


@dataclass(frozen=True, slots=True)
class Hello:
    """A participant announcing itself to the orchestrator."""

    participant: str
    pid: int
    host: str
    ready: bool
    versions: dict[str, str]


@dataclass(frozen=True, slots=True)
class Configure:
    """Orchestrator -> participant: run id and the experiment definition."""

    run_id: str
    participant: str
    experiment_toml: str


@dataclass(frozen=True, slots=True)
class Grant:
    """Participants may execute steps k < until."""

    until: int


@dataclass(frozen=True, slots=True)
class StepDone:
    """Participant -> orchestrator: last completed step (-1 = none), record batches, stats."""

    participant: str
    k: int
    final: bool
    records: tuple[tuple[str, int, bytes], ...]
    stats: dict[str, float]


@dataclass(frozen=True, slots=True)
class Abort:
    """Stop the run; says who aborted, why and at which step."""

    reason: str
    participant: str
    step: int


@dataclass(frozen=True, slots=True)
class Status:
    """Participant -> orchestrator, on request: where the step loop is right now.

    ``phase`` is one of starting, building, handshake, granted-wait, waiting (for an input;
    ``waiting_on`` names it as "producer.port@step"), running (inside its own code) or
    finished; ``step`` is the step being worked on and ``last_done`` the last completed.
    """

    participant: str
    step: int
    last_done: int
    phase: str
    waiting_on: str


@dataclass(frozen=True, slots=True)
class Probe:
    """Start-up handshake on data keys; the nonce ties an echo to its probe."""

    nonce: int


PAYLOAD_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        JointState,
        JointCommand,
        Wrench,
        NamedVector,
        Matrix,
        Prediction,
        Hello,
        Configure,
        Grant,
        StepDone,
        Abort,
        Status,
        Probe,
    )
}


@dataclass(frozen=True, slots=True)
class Envelope:
    """A decoded message: header fields plus one payload instance as ``body``."""

    run: str  # run id
    src: str  # producer participant name ("orchestrator" for control from it)
    port: str  # producer port name ("" for control messages)
    k: int  # producer step (-1 when not tied to a step)
    body: object  # one of PAYLOAD_TYPES
