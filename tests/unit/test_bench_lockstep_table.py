"""The text table of `cosim bench lockstep`: one row per configuration, unmeasured rows say why."""

from __future__ import annotations

from benchmarks.lockstep import ROWS, format_table


def test_a_row_not_measured_shows_its_reason_and_the_others_their_rate():
    figures = {key: 1000.0 * (i + 1) for i, key in enumerate(ROWS)}
    figures.update(steps=300, payload_bytes=123, helics=None,
                   not_measured={"helics": "helics is not installed"},
                   ratios={"delay1_over_delay0": 1.5})
    lines = format_table(figures).splitlines()
    assert lines[0] == "lock-step benchmark, 2-DoF arm + PD, 300 steps, payload 123 B"
    assert lines[1].split() == ["in-process", "1,000", "steps/s"]
    helics = next(line for line in lines if ROWS["helics"] in line)
    assert helics.endswith("not measured: helics is not installed")
    assert lines[-1].split() == ["delay1_over_delay0", "1.50"]
