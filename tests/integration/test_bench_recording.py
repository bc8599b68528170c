"""`cosim bench recording`: both sides write, verify and read the same records."""

from __future__ import annotations

import math

from benchmarks.recording import bench_recording, format_table


def test_bench_recording_measures_ours_and_the_mcap_package_on_the_same_records():
    result = bench_recording(count=900, rounds=1)
    assert result["records"] == 900 and result["not_measured"] == {}
    for side in ("ours", "mcap_package"):
        for key in ("write_us_per_record", "verify_us_per_record", "read_us_per_record"):
            assert math.isfinite(result[side][key]) and result[side][key] > 0, (side, key)
    assert set(result["speedup"]) == {"write", "verify", "read"}
    assert "speed-up" in format_table(result)


def test_cosim_bench_recording_prints_its_table(cli):
    done = cli.run("bench", "recording", "--records", "300")
    assert done.returncode == 0, done.stderr
    assert "ours" in done.stdout and "mcap_package" in done.stdout
