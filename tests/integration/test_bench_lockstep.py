"""`cosim bench lockstep` end to end: every figure and ratio, and its rows without HELICS."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from cosim.orchestrator import cli as cosim_cli
from tests.helpers import PATIENCE

MEASURED_WITHOUT_HELICS = ("in_process", "distributed", "distributed_insecure",
                           "distributed_delay1", "strict", "zenoh_roundtrip",
                           "distributed_mesh", "distributed_mesh_delay1",
                           "zenoh_roundtrip_tls")


@pytest.mark.skipif(importlib.util.find_spec("helics") is None,
                    reason="the HELICS row needs the bench extra: pip install -e '.[bench]'")
def test_bench_lockstep_quick_json_has_every_figure(cli):
    result = cli.run("bench", "lockstep", "--quick", "--json", "--steps", "600", timeout=PATIENCE)
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(result.stdout)
    assert figures["steps"] == 600 and figures["not_measured"] == {}
    for key in (*MEASURED_WITHOUT_HELICS, "helics"):
        assert figures["rounds"][key] == [figures[key]], key  # --quick: one round each
    ratios = figures["ratios"]
    for numerator, denominator, key in (
        ("distributed", "zenoh_roundtrip", "distributed_over_zenoh_roundtrip"),
        ("distributed", "helics", "distributed_over_helics"),
        ("distributed_delay1", "distributed", "delay1_over_delay0"),
        ("in_process", "distributed", "in_process_over_distributed"),
        ("strict", "distributed", "strict_over_distributed"),
        ("distributed", "distributed_insecure", "secure_over_insecure"),
        ("distributed_mesh", "zenoh_roundtrip", "mesh_over_zenoh_roundtrip"),
        ("distributed_mesh", "distributed", "mesh_over_star"),
        ("distributed_mesh_delay1", "zenoh_roundtrip", "mesh_delay1_over_zenoh_roundtrip"),
        ("distributed_mesh", "zenoh_roundtrip_tls", "mesh_over_zenoh_roundtrip_tls"),
    ):
        assert ratios[key] == figures[numerator] / figures[denominator], key


def test_without_helics_the_other_rows_run_and_the_helics_row_says_why(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "helics", None)  # `import helics` now raises ImportError
    code = cosim_cli.main(["bench", "lockstep", "--quick", "--json", "--steps", "300"])
    out, err = capsys.readouterr()
    assert code == 2
    figures = json.loads(out)
    assert figures["helics"] is None and "helics" not in figures["rounds"]
    assert "pip install -e '.[bench]'" in figures["not_measured"]["helics"]
    assert "distributed_over_helics" not in figures["ratios"]
    for key in MEASURED_WITHOUT_HELICS:
        assert figures["rounds"][key] == [figures[key]], key
    assert "the helics row was not measured" in err and "Traceback" not in err
