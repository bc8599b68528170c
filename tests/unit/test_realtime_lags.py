"""Real time: each process paces itself on the shared clock and keeps its lags; the run's
LagBook takes every step's latest lag, counts overruns, judges max_lag and gives the
distribution of the lags, not only the worst."""

from __future__ import annotations

import math
import time

import pytest

from cosim.services.runtime.pacing import LagBook, Pacer, monotonic_from_wall, sleep_until


def test_step_k_starts_k_periods_after_step_zero():
    pacer = Pacer(t0=100.0, period=0.001)
    assert pacer.start_of(0) == 100.0
    assert pacer.start_of(250) == pytest.approx(100.25, abs=1e-12)


def test_a_lag_is_the_finish_minus_the_steps_end_and_take_hands_each_lag_up_once():
    pacer = Pacer(t0=10.0, period=0.5)
    pacer.finished(0, 10.25)  # ends at 10.5: 0.25 s early
    pacer.finished(1, 11.25)  # ends at 11.0: 0.25 s late
    first, lags = pacer.take()
    assert first == 0
    assert list(lags) == pytest.approx([-0.25, 0.25])
    pacer.finished(2, 11.5)
    first, lags = pacer.take()
    assert (first, list(lags)) == (2, pytest.approx([0.0]))
    assert pacer.take() == (3, pacer.lags) and len(pacer.lags) == 0


def test_a_wall_clock_instant_maps_onto_the_monotonic_clock():
    before = time.monotonic()
    wall_now = time.time()
    mono = monotonic_from_wall(round((wall_now + 5.0) * 1e6))
    after = time.monotonic()
    # 5 s after "now", where now lies somewhere in [before, after] (bounds that hold however
    # slowly these lines run; 1 ms for the µs rounding and the two clocks' rates)
    elapsed = after - before
    assert before + 5.0 - elapsed - 1e-3 <= mono <= after + 5.0 + 1e-3


def test_sleep_until_returns_at_once_for_a_deadline_already_past():
    calls = []
    sleep_until(time.monotonic() - 1.0, lambda: calls.append(1))
    assert calls == []


def test_sleep_until_takes_in_messages_while_it_waits():
    calls = []

    class Taken(Exception):
        pass

    def on_wait():
        calls.append(1)
        raise Taken  # (an abort among the messages ends the wait at once)

    with pytest.raises(Taken):
        sleep_until(time.monotonic() + 600.0, on_wait)
    assert calls == [1]


def test_sleep_until_never_returns_before_the_deadline():
    deadline = time.monotonic() + 0.02
    sleep_until(deadline, lambda: None, slice_s=0.005)
    assert time.monotonic() >= deadline


def test_sleep_until_lets_on_wait_stop_the_wait_by_raising():
    class Aborted(Exception):
        pass

    def abort():
        raise Aborted

    with pytest.raises(Aborted):
        sleep_until(time.monotonic() + 60.0, abort)


def test_each_step_counts_its_latest_process():
    book = LagBook(steps=4, period=0.001, realtime_factor=1.0, max_lag=None)
    book.add(0, [0.0005, 0.0030, -0.0002, 0.0])   # the plant
    book.add(0, [0.0001, 0.0001, 0.0020, -0.001])  # the controller
    assert book.settle(3) == ""
    assert list(book.step_lags) == pytest.approx([0.0005, 0.0030, 0.0020, 0.0])
    figures = book.distribution()
    assert figures["overruns"] == 2
    assert figures["max_lag_s"] == pytest.approx(0.003)
    assert figures["overrun_fraction"] == 0.5
    assert figures["steps_timed"] == 4


def test_lags_come_in_batches_and_a_step_is_counted_once():
    book = LagBook(steps=6, period=0.001, realtime_factor=1.0, max_lag=None)
    book.add(0, [0.002, 0.0, 0.0])
    assert book.settle(2) == ""
    assert book.settle(2) == ""  # repeated: nothing counted twice
    book.add(3, [0.002, 0.002, 0.0])
    book.settle(5)
    assert book.distribution()["overruns"] == 3


def test_steps_not_yet_settled_are_left_out_of_the_distribution():
    book = LagBook(steps=10, period=0.001, realtime_factor=1.0, max_lag=None)
    book.add(0, [0.0] * 10)
    book.settle(4)
    assert book.distribution()["steps_timed"] == 5


def test_a_step_no_process_has_reported_yet_is_not_counted_as_late():
    book = LagBook(steps=3, period=0.001, realtime_factor=1.0, max_lag=None)
    assert math.isinf(book.step_lags[2]) and book.step_lags[2] < 0


def test_percentiles_in_ms_and_the_share_of_steps_that_overran():
    book = LagBook(steps=1000, period=0.001, realtime_factor=2.0, max_lag=None)
    book.add(0, [0.0002] * 990 + [0.003] * 9 + [0.020])
    book.settle(999)
    figures = book.distribution()
    assert figures["realtime_factor"] == 2.0
    assert figures["steps_timed"] == 1000
    assert figures["lag_p50_ms"] == pytest.approx(0.2, rel=1e-9)
    assert figures["lag_p99_ms"] == pytest.approx(3.0, rel=1e-9)
    assert figures["lag_p999_ms"] == pytest.approx(20.0, rel=1e-9)
    assert figures["overrun_fraction"] == 0.01
    assert figures["overruns"] == 10


def test_a_step_later_than_max_lag_gives_the_reason_to_stop_naming_the_step():
    book = LagBook(steps=10, period=0.001, realtime_factor=1.0, max_lag=0.005)
    book.add(0, [0.0, 0.001, 0.004, 0.0075, 0.009, 0.0])
    reason = book.settle(5)
    assert "step 3" in reason and "7.5 ms" in reason and "max_lag 5 ms" in reason
    assert book.distribution()["max_lag_s"] == pytest.approx(0.009)


def test_steps_whose_lags_never_came_are_counted_apart_and_every_figure_is_finite():
    book = LagBook(steps=10, period=0.001, realtime_factor=1.0, max_lag=None)
    book.add(0, [0.0] * 4)
    book.add(6, [0.002] * 4)  # steps 4 and 5 never reported
    book.settle(9)
    figures = book.distribution()
    assert figures["steps_untimed"] == 2
    assert figures["steps_timed"] == 8
    assert all(math.isfinite(v) for v in figures.values())
    assert figures["overruns"] == 4


def test_no_step_timed_says_so():
    book = LagBook(steps=10, period=0.001, realtime_factor=1.0, max_lag=None)
    figures = book.distribution()
    assert figures["steps_timed"] == 0
    assert figures["overruns"] == 0
