"""Background work (a trajectory's next chunk) runs in a real-time step loop's slack only,
and never holds back a step that needs its result."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from cosim.services.controllers.trajectories import TaskCircle
from cosim.services.robot.dynamics import ArmDynamics
from cosim.services.robot.mjcf import MODELS_DIR
from cosim.services.runtime.pacing import BackgroundGate, background

# generous: only a deadlock (a worker waiting on a gate nobody opens) comes near it
HANG = 120.0


@pytest.fixture(autouse=True)
def gate_left_open():
    yield
    background.open()


def test_only_background_threads_wait_at_their_owners_closed_gate():
    gate = BackgroundGate()
    gate.close()
    gate.pause()  # the step loop's own thread (or any other) goes straight on
    owner = threading.get_ident()
    reached = threading.Event()

    def work():
        with gate.background(owner):
            gate.pause()
            reached.set()

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    assert not reached.wait(0.05), "a background thread went through a closed gate"
    gate.open()
    assert reached.wait(HANG)
    worker.join(HANG)


def test_another_threads_steps_do_not_hold_this_threads_background_work():
    gate = BackgroundGate()
    stepping = threading.Event()
    done = threading.Event()

    def other_run():  # a real-time run on another thread, in the middle of a step
        gate.close()
        stepping.set()
        done.wait(HANG)
        gate.open()

    other = threading.Thread(target=other_run, daemon=True)
    other.start()
    assert stepping.wait(HANG)
    owner = threading.get_ident()
    reached = threading.Event()

    def work():
        with gate.background(owner):
            gate.pause()  # this thread's gate is open, whatever the other run does
            reached.set()

    threading.Thread(target=work, daemon=True).start()
    try:
        assert reached.wait(HANG), "held at another run's gate"
    finally:
        done.set()
        other.join(HANG)


def test_a_thread_is_background_only_inside_the_block():
    gate = BackgroundGate()
    with gate.background(threading.get_ident()):
        pass
    gate.close()
    gate.pause()  # no longer background: does not wait
    assert not gate.is_open()


def circle(chunk_steps: int) -> TaskCircle:
    return TaskCircle((0.6, 0.0, 0.2), 0.15, 4.0, dt=1e-3, steps=512,
                      dynamics=ArmDynamics(MODELS_DIR / "atdic_arm.xml"),
                      initial_guess=[0.3, 1.0], chunk_steps=chunk_steps)


def test_a_step_that_needs_a_held_back_chunk_gets_it_and_the_same_rows():
    whole = circle(chunk_steps=512)
    background.close()  # as while a real-time step runs: the next chunk's worker is held
    chunked = circle(chunk_steps=128)
    rows: list[np.ndarray] = []
    sampler = threading.Thread(target=lambda: rows.extend(chunked.sample(k)[0].copy()
                                                          for k in range(512)), daemon=True)
    sampler.start()
    sampler.join(HANG)
    assert not sampler.is_alive(), "sampling waited on a worker held at the closed gate"
    assert np.array_equal(np.array(rows), whole.q_des)
