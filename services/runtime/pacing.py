"""Real time: when each step may start on the shared wall clock, and how late each step ended.

In ``mode = "realtime"`` every process paces itself: step k may start at t0 + k * T (T = dt /
realtime_factor) and ends on time if it is done by t0 + (k + 1) * T. A process keeps its own
lags (finish time minus that end) in a ``Pacer`` and hands them up in batches; the
``LagBook`` of the run takes, for each step, the latest of its processes' lags (the step is
done when its last participant is), counts the overruns and judges ``max_lag``. No control
message travels per step: the grants run a window ahead as in lock-step mode.
"""

from __future__ import annotations

import array
import contextlib
import math
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np

# How long a thread that wants the GIL back (the step loop, from a sleep or a receive) waits
# for another thread of its process (a trajectory's chunk worker, say) to hand it over before
# it is forced to. CPython's default, 5 ms, is five steps at 1 kHz: with the quickstart's IK
# worker running, 60 s at 1 kHz fell behind by up to 1.1 s.
SWITCH_INTERVAL = 1e-4


_handover_lock = threading.Lock()
_handover_users = 0
_handover_previous = 0.0


@contextlib.contextmanager
def prompt_gil_handover(seconds: float = SWITCH_INTERVAL) -> Iterator[None]:
    """While stepping in real time, hand the GIL to a waiting thread within ``seconds``.

    Process-wide, so counted: with several runs in one process (a study's threads) the
    interval is restored when the last of them ends."""
    global _handover_users, _handover_previous
    with _handover_lock:
        if _handover_users == 0:
            _handover_previous = sys.getswitchinterval()
            sys.setswitchinterval(seconds)
        _handover_users += 1
    try:
        yield
    finally:
        with _handover_lock:
            _handover_users -= 1
            if _handover_users == 0:
                sys.setswitchinterval(_handover_previous)


class BackgroundGate:
    """When a step loop's background work (a trajectory's next chunk, computed ahead) may run.

    Each thread that steps has its own gate, open except while it steps in real time: it
    opens the gate while it sleeps for the clock and closes it when a step starts, so the
    background thread uses the slack and not the step's own time (on two cores, a CPU-bound
    thread beside the step loop held the GIL through the OS's time slices: 60 s at 1 kHz
    fell up to 156 ms behind). A background thread waits at the gate of the thread that
    started it (inside ``background(owner)``); any other caller of ``pause`` goes on, and
    other runs in the same process are not held by this one's steps.
    """

    def __init__(self) -> None:
        self._gates: dict[int, threading.Event] = {}
        self._lock = threading.Lock()
        self._local = threading.local()

    def _gate(self, owner: int) -> threading.Event:
        with self._lock:
            gate = self._gates.get(owner)
            if gate is None:
                gate = self._gates[owner] = threading.Event()
                gate.set()
            return gate

    @contextlib.contextmanager
    def background(self, owner: int) -> Iterator[None]:
        """The calling thread's work is background work of the thread ``owner``."""
        self._local.owner = owner
        try:
            yield
        finally:
            self._local.owner = None

    def pause(self) -> None:
        """A background thread's point to wait for its owner's slack; a no-op elsewhere."""
        owner = getattr(self._local, "owner", None)
        if owner is not None:
            self._gate(owner).wait()

    def open(self, owner: int | None = None) -> None:
        """The calling (stepping) thread's background work may run, or ``owner``'s."""
        self._gate(threading.get_ident() if owner is None else owner).set()

    def close(self) -> None:
        """The calling thread steps: its background work waits."""
        self._gate(threading.get_ident()).clear()

    def is_open(self, owner: int | None = None) -> bool:
        return self._gate(threading.get_ident() if owner is None else owner).is_set()


# the process's gates: one per stepping thread
background = BackgroundGate()


def monotonic_from_wall(start_us: int) -> float:
    """The local monotonic time of a wall-clock instant (Unix µs) told by another process.

    Read once: processes on one host share both clocks, so this is exact there; on other
    hosts it is as good as their clock synchronisation (NTP: well under a millisecond on a
    LAN). Later steps of the wall clock do not move the pace."""
    return time.monotonic() - (time.time() - start_us / 1e6)


class Pacer:
    """One process's view of the real-time schedule: step starts and the lags of its ends."""

    __slots__ = ("t0", "period", "lags", "first_unsent")

    def __init__(self, t0: float, period: float) -> None:
        self.t0 = t0  # monotonic time at which step 0 may start
        self.period = period  # wall seconds per step
        self.lags = array.array("d")  # of steps first_unsent, first_unsent + 1, ...
        self.first_unsent = 0

    def start_of(self, k: int) -> float:
        return self.t0 + k * self.period

    def finished(self, k: int, now: float) -> None:
        """Step k (the next one not yet timed) ended at monotonic time ``now``."""
        self.lags.append(now - self.t0 - (k + 1) * self.period)

    def take(self) -> tuple[int, array.array]:
        """The lags not handed up yet, and the step the first of them belongs to."""
        first, lags = self.first_unsent, self.lags
        self.lags = array.array("d")
        self.first_unsent = first + len(lags)
        return first, lags


def sleep_until(deadline: float, on_wait=None, slice_s: float = 0.005) -> None:
    """Sleep until the monotonic time ``deadline``; ``on_wait()`` runs at least every
    ``slice_s`` (a process takes in its messages, an abort among them, while it waits)."""
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            return
        if on_wait is not None:
            on_wait()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
        time.sleep(min(remaining, slice_s))


class LagBook:
    """Every step's lag (the latest of its processes'), the overruns and the max_lag verdict.

    A step overruns when it ends more than one step period after its end on the wall clock
    (it was still running when the step after next should have begun).
    """

    def __init__(self, steps: int, period: float, realtime_factor: float,
                 max_lag: float | None) -> None:
        self.period = period
        self.max_lag = max_lag
        self.step_lags = np.full(steps, -math.inf)
        self.settled = 0  # steps [0, settled) are done by everyone and counted
        self.summary: dict[str, float] = {"realtime_factor": realtime_factor, "overruns": 0,
                                          "max_lag_s": 0.0}

    def add(self, first: int, lags) -> None:
        """One process's lags of steps ``first``, ``first`` + 1, ..."""
        values = np.asarray(lags, dtype=np.float64)
        end = first + values.size
        np.maximum(self.step_lags[first:end], values, out=self.step_lags[first:end])

    def settle(self, done: int) -> str:
        """Every process has finished the steps up to ``done``: count them; the reason to stop
        the run when one of them is later than ``max_lag`` ("" when none is)."""
        if done + 1 <= self.settled:
            return ""
        new = self.step_lags[self.settled:done + 1]
        first = self.settled
        self.settled = done + 1
        summary = self.summary
        summary["overruns"] += int(np.count_nonzero(new > self.period))
        worst = int(np.argmax(new))
        summary["max_lag_s"] = max(summary["max_lag_s"], float(new[worst]))
        if self.max_lag is not None and new[worst] > self.max_lag:
            late = int(np.argmax(new > self.max_lag))
            return (f"fell behind real time by {new[late] * 1000:.1f} ms at step {first + late} "
                    f"(max_lag {self.max_lag * 1000:g} ms)")
        return ""

    def distribution(self) -> dict[str, float]:
        """summary.json's ``realtime``: the counts, and the lag percentiles (ms) and overrun
        share over the settled steps."""
        out = dict(self.summary)
        values = self.step_lags[:self.settled]
        timed = np.isfinite(values)
        if not timed.all():  # steps whose lags never came (a refused batch): said, not guessed
            out["steps_untimed"] = int(np.count_nonzero(~timed))
            values = values[timed]
        if not values.size:
            out["steps_timed"] = 0
            return out
        p50, p99, p999 = np.quantile(values, [0.5, 0.99, 0.999], method="higher") * 1e3
        out.update({"steps_timed": int(values.size), "lag_p50_ms": float(p50),
                    "lag_p99_ms": float(p99), "lag_p999_ms": float(p999),
                    "overrun_fraction": float(np.count_nonzero(values > self.period)
                                              / values.size)})
        return out
