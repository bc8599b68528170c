"""`cosim bench scale` end to end at N = 2: a table row per shape, delay and size, all measured."""

from __future__ import annotations

import importlib.util
import json

import pytest

from benchmarks.scale import DELAYS, ENGINES, SHAPES

needs_helics = pytest.mark.skipif(importlib.util.find_spec("helics") is None,
                                  reason="the HELICS rows need the bench extra: "
                                  "pip install -e '.[bench]'")


def _figure(text: str) -> float:
    return float(text.replace(",", ""))


@needs_helics
def test_bench_scale_prints_a_row_per_shape_delay_and_size_with_positive_figures(cli):
    result = cli.run("bench", "scale", "--sizes", "2,3", "--steps", "20", timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[0].startswith("scale benchmark: relay participants, 20 steps")
    rows = {(cells[0], int(cells[1]), int(cells[2])): cells[3:]
            for cells in (line.split() for line in lines[2:])}
    assert set(rows) == {(shape, delay, n) for shape in SHAPES for delay in DELAYS
                         for n in (2, 3)}
    for key, cells in rows.items():
        assert len(cells) == 7, key  # in-process, distributed, mesh, HELICS, three ratios
        # Printed rounded (a stalled run can show 0); the JSON test checks the figures are > 0.
        assert min(map(_figure, cells)) >= 0, key


@needs_helics
def test_bench_scale_json_has_every_engine_of_every_configuration(cli):
    result = cli.run("bench", "scale", "--sizes", "2", "--steps", "10", "--json", timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(result.stdout)
    assert figures["not_measured"] == {} and figures["in_process_steps"] == 100
    assert len(figures["rows"]) == len(SHAPES) * len(DELAYS)
    for row in figures["rows"]:
        for engine in ENGINES:
            assert row[engine] > 0, (row, engine)
            key = f"{engine}/{row['shape']}/d{row['delay']}/{row['n']}"
            assert figures["samples"][key] == [row[engine]], key
        assert row["distributed_over_helics"] == row["distributed"] / row["helics"]
        assert row["in_process_over_distributed"] == row["in_process"] / row["distributed"]
        assert row["mesh_over_distributed"] == row["mesh"] / row["distributed"]


def test_bench_scale_refuses_a_size_below_two(cli):
    result = cli.run("bench", "scale", "--sizes", "2,1")
    assert result.returncode == 2
    assert "--sizes: a shape needs at least 2 participants" in result.stderr
