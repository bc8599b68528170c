"""`cosim bench realtime-floor`: two bare paced loops, alone and beside a CPU hog, timed."""

from __future__ import annotations

import time

from benchmarks.realtime_floor import bench_floor, format_table, paced_loop


def test_a_paced_loop_keeps_one_lag_per_step_and_no_step_ends_before_its_work_is_done():
    lags = paced_loop(steps=50, period=0.002, work=0.0002, start_at=time.time())
    assert len(lags) == 50
    # a step starts no earlier than its start and works 0.2 ms: it ends at most 1.8 ms early
    assert min(lags) >= -0.0018 - 1e-6


def test_the_bench_runs_both_rounds_and_prints_every_loop():
    result = bench_floor(steps=200)
    for name in ("alone", "beside_a_cpu_hog"):
        assert len(result[name]) == 2
        for row in result[name]:
            assert row["steps"] == 200
            assert 0 <= row["overruns"] <= 200
            assert row["lag_p99_ms"] <= row["max_lag_ms"]
    table = format_table(result)
    assert "beside_a_cpu_hog" in table and "overruns" in table
