"""A long run holds no more memory than a short one: the recording streams to disk as the run
goes (in-process every 4096 steps, distributed through the spill file) and the references are
computed in chunks. Peak resident memory is what summary.json reports per process."""

from __future__ import annotations

import json

import pytest

from tests.helpers import arm_experiment

# Before the recording streamed, an in-process run grew by ~3.2 KB per step and the
# orchestrator by ~2.3 KB per step while stepping; the end of the run, loading the whole
# recording for the metrics and figures, by ~650 bytes a step more. Both must now be flat
# (the recording is read back window by window into running statistics).
STEPPING_GROWTH_MB = 40.0
END_GROWTH_MB = 40.0


def _peaks(cli, tmp_path, steps: int, *flags: str) -> dict[str, float]:
    label = f"run{steps}{''.join(flags)}"
    path = arm_experiment(tmp_path, name=label.replace("-", ""), steps=steps, deadline=120.0)
    out = tmp_path / label
    result = cli.run("run", str(path), "--out", str(out), "-q", *flags)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps_completed"] == steps
    # a participant's figure comes with its final report: the end of its stepping
    peaks = {"orchestrator": summary["stepping_peak_rss_mb"],
             "orchestrator at the end": summary["peak_rss_mb"]}
    for name, info in summary["participants"].items():
        if "peak_rss_mb" in info:
            peaks[name] = info["peak_rss_mb"]
    return peaks


# 10⁵ against 10⁴ steps, in-process and distributed (over that difference the old in-process
# engine grew ~290 MB and the old orchestrator ~210 MB)
@pytest.mark.parametrize(("flags", "steps"), [(("--in-process",), 100_000), ((), 100_000)],
                         ids=["in-process", "distributed"])
def test_memory_does_not_grow_with_the_run_length(cli, tmp_path, flags, steps):
    short = _peaks(cli, tmp_path, steps // 10, *flags)
    long = _peaks(cli, tmp_path, steps, *flags)
    expected = {"orchestrator", "orchestrator at the end"} | (
        set() if flags else {"plant", "controller"})
    assert set(short) == set(long) == expected
    for process, peak in long.items():
        limit = END_GROWTH_MB if process == "orchestrator at the end" else STEPPING_GROWTH_MB
        assert peak - short[process] < limit, (process, short, long)
