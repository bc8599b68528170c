"""`cosim bench abort`: a distributed run whose controller is killed ends failed, and says so."""

from __future__ import annotations

from benchmarks.abort import bench_abort, format_table


def test_bench_abort_kills_the_controller_after_the_steps_asked_and_times_the_exit():
    result = bench_abort(steps=(300,))
    (row,) = result["runs"]
    assert row["exit_code"] == 1 and row["status"] == "aborted"
    # killed once the plant and the controller had both handed over 300 steps of records
    assert row["last_completed"] + 1 >= 300
    assert row["exit_after_kill_s"] > 0
    assert "did not complete" in row["figures_not_drawn"]
    assert "exit after kill" in format_table(result)
