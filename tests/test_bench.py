"""`cosim bench lockstep` runs end to end and reports every figure and ratio it promises."""

from __future__ import annotations

import json
import math


def test_bench_lockstep_quick_json_has_every_figure(cli):
    result = cli.run("bench", "lockstep", "--quick", "--json", "--steps", "600", timeout=400)
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(result.stdout)
    for key in ("in_process", "distributed", "distributed_delay1", "strict",
                "zenoh_roundtrip", "helics"):
        assert figures[key] is not None and math.isfinite(figures[key]) and figures[key] > 0, key
    ratios = figures["ratios"]
    for key in ("distributed_over_zenoh_roundtrip", "distributed_over_helics",
                "delay1_over_delay0", "in_process_over_distributed", "strict_over_distributed"):
        assert ratios[key] > 0, key
    assert ratios["distributed_over_zenoh_roundtrip"] == figures["distributed"] / figures[
        "zenoh_roundtrip"]
