"""Joint-space control laws as small pure classes, registered by name in LAWS."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from services.controllers.dynamics import ArmDynamics


def gain_vector(name: str, gain: Sequence[float] | float, n: int) -> np.ndarray:
    """A diagonal gain: n non-negative numbers, or one number for every joint."""
    array = np.asarray(gain, dtype=np.float64)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ValueError(f"{name} needs {n} values (one per joint), got shape {array.shape}")
    if not np.all(np.isfinite(array)) or np.any(array < 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {array.tolist()}")
    array.setflags(write=False)
    return array


class PDGravity:
    """PD with gravity compensation: τ = Kp e + Kd ė + G(q), e = q_des − q, ė = q̇_des − q̇.

    Holds a setpoint with zero steady-state error when G is exact (the gravity term cancels
    the load; the PD part is then a spring-damper about q_des). Kp, Kd are diagonal.
    """

    default_kp = 400.0
    default_kd = 60.0

    def __init__(
        self, kp: Sequence[float] | float, kd: Sequence[float] | float, dynamics: ArmDynamics
    ) -> None:
        self.kp = gain_vector("kp", kp, dynamics.nv)
        self.kd = gain_vector("kd", kd, dynamics.nv)
        self.dynamics = dynamics

    def compute(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        q_des: np.ndarray,
        dq_des: np.ndarray,
        ddq_des: np.ndarray,
    ) -> np.ndarray:
        tau = self.dynamics.gravity(q)
        tau += self.kp * (q_des - q)
        tau += self.kd * (dq_des - dq)
        return tau


class ComputedTorque:
    """Computed torque: τ = M(q)(q̈_d + Kd ė + Kp e) + C(q,q̇)q̇ + G(q).

    Evaluated as one RNEA call with the reference acceleration a = q̈_d + Kd ė + Kp e, which
    is exactly M(q) a + C(q,q̇)q̇ + G(q) without forming M. With an exact model the error
    obeys ë + Kd ė + Kp e = 0 (critically damped for Kd = 2√Kp, the default 400 / 40).
    """

    default_kp = 400.0
    default_kd = 40.0

    def __init__(
        self, kp: Sequence[float] | float, kd: Sequence[float] | float, dynamics: ArmDynamics
    ) -> None:
        self.kp = gain_vector("kp", kp, dynamics.nv)
        self.kd = gain_vector("kd", kd, dynamics.nv)
        self.dynamics = dynamics

    def compute(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        q_des: np.ndarray,
        dq_des: np.ndarray,
        ddq_des: np.ndarray,
    ) -> np.ndarray:
        reference = self.kp * (q_des - q)
        reference += self.kd * (dq_des - dq)
        reference += ddq_des
        return self.dynamics.inverse_dynamics(q, dq, reference)


# Laws by the name an experiment file uses; a new law is a class with the same constructor
# (kp, kd, dynamics), default_kp/default_kd and compute(), added here.
LAWS: dict[str, type] = {"pd": PDGravity, "computed_torque": ComputedTorque}
