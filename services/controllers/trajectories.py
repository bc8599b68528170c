"""Reference trajectories, precomputed for every step so that sampling one is an index."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from services.controllers.dynamics import ArmDynamics

# Which two world axes span each supported circle plane (first axis gets r·cos, second r·sin).
PLANES: dict[str, tuple[int, int]] = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def _per_joint(name: str, values: Sequence[float] | float, n: int) -> np.ndarray:
    """A per-joint vector: n numbers, or one number for every joint."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ValueError(f"{name} needs {n} values (one per joint), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def _frozen(array: np.ndarray) -> np.ndarray:
    # Rows of these arrays go out as message fields; read-only keeps a consumer from editing
    # the reference of every later step through a shared view.
    array.setflags(write=False)
    return array


class SampledTrajectory:
    """q_des, dq_des, ddq_des (steps × n) and ee_des (steps × 3), sampled at t = k·dt.

    After the last step the reference holds its final sample (the controller may be asked for
    a step beyond the planned horizon, e.g. by a longer run than the trajectory was built for).
    """

    def __init__(
        self,
        dt: float,
        q_des: np.ndarray,
        dq_des: np.ndarray,
        ddq_des: np.ndarray,
        ee_des: np.ndarray,
    ) -> None:
        steps = q_des.shape[0]
        if steps < 1:
            raise ValueError("a trajectory needs at least one step")
        for name, array, width in (
            ("dq_des", dq_des, q_des.shape[1]),
            ("ddq_des", ddq_des, q_des.shape[1]),
            ("ee_des", ee_des, 3),
        ):
            if array.shape != (steps, width):
                raise ValueError(f"{name} has shape {array.shape}, expected {(steps, width)}")
        self.dt = float(dt)
        self.steps = steps
        self.q_des = _frozen(np.ascontiguousarray(q_des, dtype=np.float64))
        self.dq_des = _frozen(np.ascontiguousarray(dq_des, dtype=np.float64))
        self.ddq_des = _frozen(np.ascontiguousarray(ddq_des, dtype=np.float64))
        self.ee_des = _frozen(np.ascontiguousarray(ee_des, dtype=np.float64))
        self._last = steps - 1

    def sample(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(q_des, dq_des, ddq_des, ee_des) of step k, as read-only row views."""
        i = k if 0 <= k <= self._last else (self._last if k > self._last else 0)
        return self.q_des[i], self.dq_des[i], self.ddq_des[i], self.ee_des[i]


def _time(dt: float, steps: int) -> np.ndarray:
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    return np.arange(steps, dtype=np.float64) * dt


class JointSinusoid(SampledTrajectory):
    """q_des_i(t) = offset_i + amplitude_i · sin(2π f_i t + phase_i), derivatives analytic.

    ee_des is the forward kinematics of q_des through ``dynamics``.
    """

    def __init__(
        self,
        offset: Sequence[float] | float,
        amplitude: Sequence[float] | float,
        frequency_hz: Sequence[float] | float,
        phase: Sequence[float] | float,
        *,
        dt: float,
        steps: int,
        dynamics: ArmDynamics,
    ) -> None:
        n = dynamics.nv
        offset_v = _per_joint("offset", offset, n)
        amplitude_v = _per_joint("amplitude", amplitude, n)
        omega = 2.0 * math.pi * _per_joint("frequency_hz", frequency_hz, n)
        phase_v = _per_joint("phase", phase, n)
        t = _time(dt, steps)[:, None]
        angle = omega * t + phase_v
        sin, cos = np.sin(angle), np.cos(angle)
        q_des = offset_v + amplitude_v * sin
        dq_des = amplitude_v * omega * cos
        ddq_des = -amplitude_v * omega**2 * sin
        ee_des = np.array([dynamics.ee_position(q) for q in q_des])
        super().__init__(dt, q_des, dq_des, ddq_des, ee_des)


class JointMotion(Protocol):
    """A joint-space motion model: (q, q̇, q̈) of its joints at time t."""

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


class SampledJointMotion(SampledTrajectory):
    """Joint references sampled from a motion model (a gait, say) at t = k·dt.

    Column i of ``motion.sample(t)`` is the reference of dof ``dofs[i]``; each dof in
    ``copies`` gets the reference of the dof it maps to (a series elastic rotor follows its
    link: a zero-deflection reference, the law works out the deflection it needs). Every dof
    must be one of the two, so no joint is silently held at zero. ee_des is the forward
    kinematics of q_des through ``dynamics``.
    """

    def __init__(self, motion: JointMotion, dofs: Sequence[int], copies: Mapping[int, int], *,
                 dt: float, steps: int, dynamics: ArmDynamics) -> None:
        n = dynamics.nv
        covered = sorted([*dofs, *copies])
        if covered != list(range(n)) or any(src not in dofs for src in copies.values()):
            raise ValueError(f"the motion's dofs {list(dofs)} and their copies {dict(copies)} "
                             f"must cover each of the {n} dofs once")
        t = _time(dt, steps)
        q_des, dq_des, ddq_des = np.zeros((steps, n)), np.zeros((steps, n)), np.zeros((steps, n))
        columns = list(dofs)
        for k, time in enumerate(t):
            q_des[k, columns], dq_des[k, columns], ddq_des[k, columns] = motion.sample(time)
        for dst, src in copies.items():
            q_des[:, dst], dq_des[:, dst], ddq_des[:, dst] = (
                q_des[:, src], dq_des[:, src], ddq_des[:, src])
        ee_des = np.array([dynamics.ee_position(q) for q in q_des])
        super().__init__(dt, q_des, dq_des, ddq_des, ee_des)


class TaskCircle(SampledTrajectory):
    """A circle of the end-effector site, turned into joint references by inverse kinematics.

    x_des(t) = center + radius·(cos θ·a + sin θ·b), θ = start_angle + 2π t / period, with
    (a, b) the unit axes of ``plane`` ("xz": a = x, b = z, so θ grows counter-clockwise seen
    with x to the right and z up). Each q_des is solved by damped least squares, warm-started
    from the previous step's solution (the first from ``initial_guess``), and must reproduce
    x_des to ``tolerance`` metres, otherwise ValueError names the first unreachable time.
    dq_des = J⁺ ẋ_des and ddq_des = J⁺ (ẍ_des − J̇ q̇_des), both at q_des.
    """

    def __init__(
        self,
        center: Sequence[float],
        radius: float,
        period_s: float,
        *,
        dt: float,
        steps: int,
        dynamics: ArmDynamics,
        initial_guess: Sequence[float] | float,
        plane: str = "xz",
        start_angle_rad: float = 0.0,
        tolerance: float = 1e-9,
        damping: float = 1e-3,
        max_iterations: int = 200,
    ) -> None:
        if plane not in PLANES:
            raise ValueError(f"unknown plane {plane!r}; valid planes: {', '.join(PLANES)}")
        if not radius > 0.0 or not period_s > 0.0:
            raise ValueError(f"radius and period must be > 0, got {radius!r}, {period_s!r}")
        centre = np.asarray(center, dtype=np.float64)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f"center must be 3 finite numbers, got {center!r}")
        self.center = centre
        self.radius = float(radius)
        self.period_s = float(period_s)
        self.plane = plane
        self.start_angle_rad = float(start_angle_rad)
        t = _time(dt, steps)
        omega = 2.0 * math.pi / self.period_s
        theta = self.start_angle_rad + omega * t
        a, b = PLANES[plane]
        cos, sin = np.cos(theta), np.sin(theta)
        x_des = np.tile(centre, (steps, 1))
        x_des[:, a] += self.radius * cos
        x_des[:, b] += self.radius * sin
        xd_des = np.zeros((steps, 3))
        xd_des[:, a] = -self.radius * omega * sin
        xd_des[:, b] = self.radius * omega * cos
        xdd_des = np.zeros((steps, 3))
        xdd_des[:, a] = -self.radius * omega**2 * cos
        xdd_des[:, b] = -self.radius * omega**2 * sin

        n = dynamics.nv
        q = _per_joint("initial_guess", initial_guess, n).copy()
        solver = _DampedLeastSquares(dynamics, damping, max_iterations)
        q_des = np.empty((steps, n))
        dq_des = np.empty((steps, n))
        ddq_des = np.empty((steps, n))
        for k in range(steps):
            if k > 0:
                # Warm start from the previous solution, carried along its own motion: the
                # second-order prediction is within O(dt³) of the answer, so one or two
                # Newton steps finish it.
                q = q_des[k - 1] + dt * dq_des[k - 1] + (0.5 * dt * dt) * ddq_des[k - 1]
            q, jac, residual = solver.solve(x_des[k], q)
            if not residual < tolerance:
                raise ValueError(
                    f"circle unreachable: at t = {t[k]:.6g} s (step {k}) the target "
                    f"{np.round(x_des[k], 6).tolist()} m is missed by {residual:.3g} m "
                    f"(tolerance {tolerance:g} m); move the centre inward or shrink the radius"
                )
            pinv = np.linalg.pinv(jac)
            dq = pinv @ xd_des[k]
            q_des[k] = q
            dq_des[k] = dq
            ddq_des[k] = pinv @ (xdd_des[k] - dynamics.ee_bias_acceleration(q, dq))
        super().__init__(dt, q_des, dq_des, ddq_des, x_des)


class _DampedLeastSquares:
    """Position IK: Δq = (JᵀJ + λ²I)⁻¹ Jᵀ e, iterated until the residual stops shrinking."""

    # A first solve from a far guess must not leap across the workspace in one step.
    _MAX_STEP_RAD = 0.5

    def __init__(self, dynamics: ArmDynamics, damping: float, max_iterations: int) -> None:
        self.dynamics = dynamics
        self.damping2 = np.eye(dynamics.nv) * damping**2
        self.max_iterations = max_iterations

    def solve(self, target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(q, J(q), residual) for the best q found from q0."""
        q = q0.copy()
        pos, jac = self.dynamics.ee_position_jacobian(q)
        error = target - pos
        residual = math.sqrt(float(error @ error))
        for _ in range(self.max_iterations):
            # Well below the 1e-9 m acceptance, at the level of double rounding of ~1 m.
            if residual < 1e-13:
                break
            step = np.linalg.solve(jac.T @ jac + self.damping2, jac.T @ error)
            norm = math.sqrt(float(step @ step))
            if norm > self._MAX_STEP_RAD:
                step *= self._MAX_STEP_RAD / norm
            candidate = q + step
            pos_c, jac_c = self.dynamics.ee_position_jacobian(candidate)
            error_c = target - pos_c
            residual_c = math.sqrt(float(error_c @ error_c))
            if residual_c >= residual and norm < 1e-12:
                break
            q, jac, error, residual = candidate, jac_c, error_c, residual_c
        return q, jac, residual
