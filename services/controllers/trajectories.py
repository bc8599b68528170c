"""Reference trajectories, computed ahead in chunks so that sampling one is an index."""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from cosim.services.robot.dynamics import ArmDynamics
from cosim.services.robot.ik import RedundantIK
from cosim.services.robot.planes import PLANES
from cosim.services.runtime.pacing import background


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


# Steps per chunk: 33 s at a 1 ms step. A run no longer than this is computed (and so fully
# checked) before it starts; a longer one holds at most three chunks, about 0.8 MB per joint.
CHUNK_STEPS = 32768
# Rows computed between two chances for the stepping thread to take the GIL back.
_SLICE_ROWS = 64

Rows = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class _Chunk:
    """One chunk's rows, computed by the stepping thread or ahead of need by a worker."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.rows: Rows | None = None
        self.carry: Any = None
        self.error: BaseException | None = None


class SampledTrajectory:
    """q_des, dq_des, ddq_des (n each) and ee_des (3) of every step, sampled at t = k·dt.

    Computed in chunks of ``chunk_steps`` steps, so that neither memory nor start-up time
    grows with the run's length: the first chunk at construction (a run that fits in one is
    computed and checked before it starts, as a problem in the first chunk of a longer one
    is), each later one on a worker thread while the run is in the chunk before it. A chunk
    continues exactly where the previous one ended (the warm starts and integrators carry
    across), so the rows are the same floats whatever the chunk size. A problem found in a
    later chunk (an unreachable point) is raised by ``sample`` at the first step of that chunk.

    Subclasses compute rows with their own copy of the robot model (``_private``): the law
    shares the controller's, and pinocchio's Data is not thread-safe. They implement
    ``_rows(start, stop, carry) -> (q, dq, ddq, ee, carry)``; ``carry`` is what a row needs
    from the one before it (None before step 0, and always for a ``_memoryless`` reference,
    which can jump straight to any chunk; the others compute a jump ahead in order).

    After the last step the reference holds its final sample (the controller may be asked for
    a step beyond the planned horizon, e.g. by a longer run than the trajectory was built for).
    ``q_des``, ``dq_des``, ``ddq_des`` and ``ee_des`` are the whole arrays, computed on first
    use (for tests and benchmarks; a run never asks for them).
    """

    # True where a row needs nothing from the one before it (carry is always None)
    _memoryless = False

    def __init__(self, dt: float, steps: int, n: int, *, chunk_steps: int | None = None) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if steps < 1:
            raise ValueError(f"a trajectory needs at least one step, got {steps!r}")
        chunk = CHUNK_STEPS if chunk_steps is None else int(chunk_steps)
        if chunk < 1:
            raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps!r}")
        self.dt = float(dt)
        self.steps = int(steps)
        self.n = int(n)
        self.chunk_steps = chunk
        self._last = self.steps - 1
        self._chunks: dict[int, _Chunk] = {}
        self._worker: threading.Thread | None = None
        self._worker_owner = 0  # the thread that started it: its real-time slack is the worker's
        self._current = -1
        self._rows_now: Rows | None = None
        self._full: Rows | None = None

    def _rows(self, start: int, stop: int, carry: Any) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray, np.ndarray, Any]:
        raise NotImplementedError

    def _begin(self) -> None:
        """Compute the first chunk now: constructors call it once their fields are set."""
        self._use(0)

    def sample(self, k: int) -> Rows:
        """(q_des, dq_des, ddq_des, ee_des) of step k, as read-only row views."""
        i = k if 0 <= k <= self._last else (self._last if k > self._last else 0)
        c, j = divmod(i, self.chunk_steps)
        if c != self._current:
            self._use(c)
        q, dq, ddq, ee = self._rows_now  # type: ignore[misc]
        return q[j], dq[j], ddq[j], ee[j]

    # -- chunks ---------------------------------------------------------------------------

    def _use(self, c: int) -> None:
        """Make chunk c current: wait for it or compute it, keep its neighbours, and start
        the next one ahead of need."""
        self._wait_for_worker()
        chunk = self._chunks.get(c)
        if chunk is None:
            chunk = self._compute_from_nearest(c)
        if chunk.error is not None:
            raise chunk.error
        self._chunks = {i: ch for i, ch in self._chunks.items() if c - 1 <= i <= c + 1}
        self._current, self._rows_now = c, chunk.rows
        following = c + 1
        if following * self.chunk_steps <= self._last and following not in self._chunks:
            ahead = _Chunk()
            self._chunks[following] = ahead
            self._worker_owner = threading.get_ident()
            self._worker = threading.Thread(
                target=self._fill, args=(ahead, following, chunk.carry, True),
                name="trajectory-chunk", daemon=True)
            self._worker.start()

    def _wait_for_worker(self) -> None:
        if self._worker is not None:
            # The step needs it now: a worker held back for real time's slack must go on.
            background.open(self._worker_owner)
            self._worker.join()
            self._worker = None

    def _compute_from_nearest(self, c: int) -> _Chunk:
        """Chunk c, computed in order from the nearest kept chunk before it (or step 0); a
        reference whose rows need nothing from the row before computes chunk c alone."""
        before = [i for i, ch in self._chunks.items() if i < c and ch.error is None]
        first = c - 1 if self._memoryless else (max(before) if before else -1)
        carry = self._chunks[first].carry if first in self._chunks else None
        chunk = _Chunk()
        for i in range(first + 1, c + 1):
            chunk = _Chunk()
            self._fill(chunk, i, carry, False)
            if chunk.error is not None:
                break
            carry = chunk.carry
        self._chunks[c] = chunk
        return chunk

    def _fill(self, chunk: _Chunk, c: int, carry: Any, yielding: bool) -> None:
        start = c * self.chunk_steps
        stop = min(start + self.chunk_steps, self.steps)
        parts: list[tuple[np.ndarray, ...]] = []
        gate = (background.background(self._worker_owner) if yielding
                else contextlib.nullcontext())
        try:
            with gate:
                for first in range(start, stop, _SLICE_ROWS):
                    background.pause()  # (real time: only in the step loop's slack)
                    *rows, carry = self._rows(first, min(first + _SLICE_ROWS, stop), carry)
                    parts.append(tuple(rows))
                    if yielding:
                        time.sleep(0)  # let the stepping thread have the GIL between slices
            chunk.rows = tuple(_frozen(np.ascontiguousarray(np.concatenate(column),
                                                            dtype=np.float64))
                               for column in zip(*parts, strict=True))  # type: ignore[assignment]
            chunk.carry = carry
        except BaseException as err:  # raised where the run reaches it
            chunk.error = err
        finally:
            chunk.done.set()

    # -- whole arrays (tests, benchmarks) --------------------------------------------------

    def _whole(self) -> Rows:
        if self._full is None:
            self._wait_for_worker()  # one computation at a time: they share the model's Data
            parts, carry = [], None
            for first in range(0, self.steps, _SLICE_ROWS):
                *rows, carry = self._rows(first, min(first + _SLICE_ROWS, self.steps), carry)
                parts.append(tuple(rows))
            self._full = tuple(_frozen(np.ascontiguousarray(np.concatenate(column),
                                                           dtype=np.float64))
                               for column in zip(*parts, strict=True))  # type: ignore[assignment]
        return self._full  # type: ignore[return-value]

    @property
    def q_des(self) -> np.ndarray:
        return self._whole()[0]

    @property
    def dq_des(self) -> np.ndarray:
        return self._whole()[1]

    @property
    def ddq_des(self) -> np.ndarray:
        return self._whole()[2]

    @property
    def ee_des(self) -> np.ndarray:
        return self._whole()[3]


def _private(dynamics: ArmDynamics) -> ArmDynamics:
    """A copy of the robot model with its own pinocchio Data, for a trajectory's worker."""
    return ArmDynamics(dynamics.model_path, dynamics.mass_error, dynamics.ee_site)


def _time(dt: float, start: int, stop: int) -> np.ndarray:
    # k·dt with k exact: a chunk's times are the same floats as the whole run's
    return np.arange(start, stop, dtype=np.float64) * dt


def _check_time(dt: float, steps: int) -> None:
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")


class JointSinusoid(SampledTrajectory):
    """q_des_i(t) = offset_i + amplitude_i · sin(2π f_i t + phase_i), derivatives analytic.

    ee_des is the forward kinematics of q_des through ``dynamics``.
    """

    _memoryless = True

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
        chunk_steps: int | None = None,
    ) -> None:
        n = dynamics.nv
        self._offset = _per_joint("offset", offset, n)
        self._amplitude = _per_joint("amplitude", amplitude, n)
        self._omega = 2.0 * math.pi * _per_joint("frequency_hz", frequency_hz, n)
        self._phase = _per_joint("phase", phase, n)
        _check_time(dt, steps)
        self._dynamics = _private(dynamics)
        super().__init__(dt, steps, n, chunk_steps=chunk_steps)
        self._begin()

    def _rows(self, start: int, stop: int, carry: Any):
        t = _time(self.dt, start, stop)[:, None]
        angle = self._omega * t + self._phase
        sin, cos = np.sin(angle), np.cos(angle)
        q_des = self._offset + self._amplitude * sin
        dq_des = self._amplitude * self._omega * cos
        ddq_des = -self._amplitude * self._omega**2 * sin
        ee_des = np.array([self._dynamics.ee_position(q) for q in q_des])
        return q_des, dq_des, ddq_des, ee_des, None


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

    _memoryless = True

    def __init__(self, motion: JointMotion, dofs: Sequence[int], copies: Mapping[int, int], *,
                 dt: float, steps: int, dynamics: ArmDynamics,
                 chunk_steps: int | None = None) -> None:
        n = dynamics.nv
        covered = sorted([*dofs, *copies])
        if covered != list(range(n)) or any(src not in dofs for src in copies.values()):
            raise ValueError(f"the motion's dofs {list(dofs)} and their copies {dict(copies)} "
                             f"must cover each of the {n} dofs once")
        _check_time(dt, steps)
        self._motion = motion
        self._columns = list(dofs)
        self._copies = dict(copies)
        self._dynamics = _private(dynamics)
        super().__init__(dt, steps, n, chunk_steps=chunk_steps)
        self._begin()

    def _rows(self, start: int, stop: int, carry: Any):
        rows = stop - start
        q_des, dq_des, ddq_des = (np.zeros((rows, self.n)) for _ in range(3))
        for r, time_s in enumerate(_time(self.dt, start, stop)):
            q_des[r, self._columns], dq_des[r, self._columns], ddq_des[r, self._columns] = (
                self._motion.sample(time_s))
        for dst, src in self._copies.items():
            q_des[:, dst], dq_des[:, dst], ddq_des[:, dst] = (
                q_des[:, src], dq_des[:, src], ddq_des[:, src])
        ee_des = np.array([self._dynamics.ee_position(q) for q in q_des])
        return q_des, dq_des, ddq_des, ee_des, None


class _SolvedPath(SampledTrajectory):
    """A site path turned into joint references by damped least-squares IK, row by row.

    Each q_des is solved warm-started from the previous step's solution carried along its own
    motion (the first from ``initial_guess``) and must reproduce x_des to ``tolerance``
    metres, otherwise ValueError names the first unreachable time. dq_des = J⁺ ẋ_des and
    ddq_des = J⁺ (ẍ_des − J̇ q̇_des), both at q_des.
    """

    _what = "path unreachable"
    _hint = "move the path inward or make it smaller"

    def __init__(self, *, dt: float, steps: int, dynamics: ArmDynamics,
                 initial_guess: Sequence[float] | float, tolerance: float, damping: float,
                 max_iterations: int, chunk_steps: int | None) -> None:
        _check_time(dt, steps)
        self._dynamics = _private(dynamics)
        self._initial = _per_joint("initial_guess", initial_guess, dynamics.nv).copy()
        self._solver = DampedLeastSquares(self._dynamics, damping, max_iterations)
        self._tolerance = tolerance
        super().__init__(dt, steps, dynamics.nv, chunk_steps=chunk_steps)
        self._begin()

    def _site_path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, ẋ, ẍ) of the site at the times t, one row each."""
        raise NotImplementedError

    def _rows(self, start: int, stop: int, carry: Any):
        t = _time(self.dt, start, stop)
        x_des, xd_des, xdd_des = self._site_path(t)
        q_des, dq_des, ddq_des, carry = _solve_path(
            x_des, xd_des, xdd_des, t, start, self.dt, self._dynamics, self._solver,
            self._initial, carry, self._tolerance, self._what, self._hint)
        return q_des, dq_des, ddq_des, x_des, carry


class TaskCircle(_SolvedPath):
    """A circle of the end-effector site, turned into joint references by inverse kinematics.

    x_des(t) = center + radius·(cos θ·a + sin θ·b), θ = start_angle + 2π t / period, with
    (a, b) the unit axes of ``plane`` ("xz": a = x, b = z, so θ grows counter-clockwise seen
    with x to the right and z up). The inverse kinematics is _SolvedPath's: damped least
    squares warm-started step to step, each solution checked to ``tolerance`` metres.
    """

    _what = "circle unreachable"
    _hint = "move the centre inward or shrink the radius"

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
        chunk_steps: int | None = None,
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
        super().__init__(dt=dt, steps=steps, dynamics=dynamics, initial_guess=initial_guess,
                         tolerance=tolerance, damping=damping, max_iterations=max_iterations,
                         chunk_steps=chunk_steps)

    def _site_path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = t.shape[0]
        omega = 2.0 * math.pi / self.period_s
        theta = self.start_angle_rad + omega * t
        a, b = PLANES[self.plane]
        cos, sin = np.cos(theta), np.sin(theta)
        x_des = np.tile(self.center, (rows, 1))
        x_des[:, a] += self.radius * cos
        x_des[:, b] += self.radius * sin
        xd_des = np.zeros((rows, 3))
        xd_des[:, a] = -self.radius * omega * sin
        xd_des[:, b] = self.radius * omega * cos
        xdd_des = np.zeros((rows, 3))
        xdd_des[:, a] = -self.radius * omega**2 * cos
        xdd_des[:, b] = -self.radius * omega**2 * sin
        return x_des, xd_des, xdd_des


class TaskPath(_SolvedPath):
    """Any task-space reference of the end-effector site, turned into joint references.

    ``reference.sample(t)`` gives (x, ẋ, ẍ) (3 values each, world axes), for instance a
    references.PolarCurve or BlendedSquare. The inverse kinematics is _SolvedPath's: damped
    least squares warm-started along the previous step's motion, each solution checked to
    ``tolerance`` metres (ValueError at the first unreachable time), dq_des = J⁺ ẋ and
    ddq_des = J⁺ (ẍ − J̇ q̇).
    """

    def __init__(
        self,
        reference: Reference,
        *,
        dt: float,
        steps: int,
        dynamics: ArmDynamics,
        initial_guess: Sequence[float] | float,
        tolerance: float = 1e-9,
        damping: float = 1e-3,
        max_iterations: int = 200,
        chunk_steps: int | None = None,
    ) -> None:
        self._reference = reference
        super().__init__(dt=dt, steps=steps, dynamics=dynamics, initial_guess=initial_guess,
                         tolerance=tolerance, damping=damping, max_iterations=max_iterations,
                         chunk_steps=chunk_steps)

    def _site_path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = t.shape[0]
        x_des, xd_des, xdd_des = (np.empty((rows, 3)) for _ in range(3))
        for r, time_s in enumerate(t):
            x_des[r], xd_des[r], xdd_des[r] = self._reference.sample(float(time_s))[:3]
        return x_des, xd_des, xdd_des


class RedundantTaskPath(SampledTrajectory):
    """A task path of a redundant arm (more joints than the site's 3 coordinates).

    Plain damped least squares, warm-started step to step, leaves the arm free in its null
    space, where it drifts lap after lap along a closed path (docs/reading.md 000.3). This
    path uses ik.RedundantIK instead: closed-loop differential IK with a null-space posture
    term pulling toward ``posture`` (the trajectory's ``initial_guess``), integrated by RK4;
    its q̇ and q̈ are the law's exact rates. The task error must stay below ``tolerance``
    (ValueError at the worst time of the first slice where it does not, like TaskPath).
    """

    def __init__(self, reference: Reference, *, dt: float, steps: int, dynamics: ArmDynamics,
                 posture: Sequence[float] | float, posture_gain: float = 2.0,
                 tolerance: float = 1e-5, chunk_steps: int | None = None) -> None:
        _check_time(dt, steps)
        q_rest = _per_joint("initial_guess", posture, dynamics.nv)
        self._reference = reference
        self._solver = RedundantIK(_private(dynamics), q_rest, posture_gain=posture_gain)
        self._tolerance = tolerance
        super().__init__(dt, steps, dynamics.nv, chunk_steps=chunk_steps)
        self._begin()

    def _rows(self, start: int, stop: int, carry: Any):
        path = self._solver.track(lambda time_s: self._reference.sample(time_s)[:3],
                                  dt=self.dt, steps=stop - start, q0=carry, start=start)
        worst = int(np.argmax(path.task_error))
        if not path.task_error[worst] < self._tolerance:
            raise ValueError(
                f"path unreachable: at t = {path.times[worst]:.6g} s (step {start + worst}) "
                f"the site misses the path by {path.task_error[worst]:.3g} m (tolerance "
                f"{self._tolerance:g} m); move the path inward, make it smaller or slower, or "
                "change initial_guess (the posture)")
        x_des = np.array([self._reference.sample(float(time_s))[0] for time_s in path.times])
        return path.q, path.dq, path.ddq, x_des, path.q_next


class Reference(Protocol):
    """A reference (references.AnalyticReference): ``sample(t)`` gives the position and its
    first two derivatives, one value per joint each, or x, ẋ, ẍ in world axes for a task path."""

    def sample(self, t: float, derivatives: int = 2) -> tuple[np.ndarray, ...]: ...


class SampledReference(SampledTrajectory):
    """A joint-space reference (references.PointToPoint, Chirp, HoldThenSine, ...) sampled at
    t = k·dt: column i is joint i. ee_des is the forward kinematics of q_des."""

    _memoryless = True

    def __init__(self, reference: Reference, *, dt: float, steps: int,
                 dynamics: ArmDynamics, chunk_steps: int | None = None) -> None:
        _check_time(dt, steps)
        self._reference = reference
        self._dynamics = _private(dynamics)
        super().__init__(dt, steps, dynamics.nv, chunk_steps=chunk_steps)
        self._begin()

    def _rows(self, start: int, stop: int, carry: Any):
        rows = stop - start
        q_des, dq_des, ddq_des = (np.empty((rows, self.n)) for _ in range(3))
        for r, time_s in enumerate(_time(self.dt, start, stop)):
            q, dq, ddq = self._reference.sample(float(time_s))[:3]
            if np.shape(q) != (self.n,):
                raise ValueError(f"the reference gives {np.shape(q)} values, the model has "
                                 f"{self.n} joints")
            q_des[r], dq_des[r], ddq_des[r] = q, dq, ddq
        ee_des = np.array([self._dynamics.ee_position(q) for q in q_des])
        return q_des, dq_des, ddq_des, ee_des, None


def _solve_path(
    x_des: np.ndarray, xd_des: np.ndarray, xdd_des: np.ndarray, t: np.ndarray, start: int,
    dt: float, dynamics: ArmDynamics, solver: DampedLeastSquares, initial_guess: np.ndarray,
    carry: tuple[np.ndarray, np.ndarray, np.ndarray] | None, tolerance: float, what: str,
    hint: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(q_des, dq_des, ddq_des, last row) of rows start… of a sampled site path by damped
    least-squares IK, continuing from ``carry`` (the previous row; None at step 0)."""
    rows, n = x_des.shape[0], dynamics.nv
    q_des = np.empty((rows, n))
    dq_des = np.empty((rows, n))
    ddq_des = np.empty((rows, n))
    for r in range(rows):
        if carry is None:
            q = initial_guess.copy()
        else:
            # Warm start from the previous solution, carried along its own motion: the
            # second-order prediction is within O(dt³) of the answer, so one or two
            # Newton steps finish it.
            q_prev, dq_prev, ddq_prev = carry
            q = q_prev + dt * dq_prev + (0.5 * dt * dt) * ddq_prev
        background.pause()  # a row is ~60 µs; a slice of 64 would not fit a 1 ms step's slack
        q, jac, residual = solver.solve(x_des[r], q)
        if not residual < tolerance:
            raise ValueError(
                f"{what}: at t = {t[r]:.6g} s (step {start + r}) the target "
                f"{np.round(x_des[r], 6).tolist()} m is missed by {residual:.3g} m "
                f"(tolerance {tolerance:g} m); {hint}"
            )
        pinv = np.linalg.pinv(jac)
        dq = pinv @ xd_des[r]
        q_des[r] = q
        dq_des[r] = dq
        ddq_des[r] = pinv @ (xdd_des[r] - dynamics.ee_bias_acceleration(q, dq))
        carry = (q_des[r], dq_des[r], ddq_des[r])
    return q_des, dq_des, ddq_des, carry  # type: ignore[return-value]


class DampedLeastSquares:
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
