"""Soak benchmark: a long run in-process and distributed, peak memory per process and the rate
over time (issue 13: a 10⁶-step run in flat memory)."""

from __future__ import annotations

import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from benchmarks.lockstep import BENCH_EXPERIMENT
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute
from cosim.services.runtime.memory import peak_rss_mb


def _rates(pace: list[list[float]]) -> list[float]:
    """Steps per second in each window between two pace samples."""
    rates, previous = [], (0.0, 0)
    for t, k in pace:
        if t > previous[0]:
            rates.append((k - previous[1]) / (t - previous[0]))
        previous = (t, k)
    return rates


def soak_one(steps: int, in_process: bool, folder: Path) -> dict[str, Any]:
    """One soak run's figures: rate, wall time, peak RSS per process, rate drift. The loop is
    the lock-step benchmark's (the 2-DoF arm under PD on a joint sinusoid), the cheapest real
    one, so the figures are the runtime's and the recording's, not a law's."""
    path = folder / f"soak-{'in' if in_process else 'dist'}.toml"
    path.write_text(BENCH_EXPERIMENT.format(steps=steps, mode="lockstep", delay=0))
    began = time.perf_counter()
    code, _run, summary = execute(load_experiment(path), folder / path.stem,
                                  in_process=in_process, quiet=True)
    whole_call = time.perf_counter() - began
    if code != 0:
        raise RuntimeError(f"the soak run failed: {summary.get('reason')}")
    rates = _rates(summary["pace"])
    tenth = max(1, len(rates) // 10)
    first, last = rates[:tenth], rates[-tenth:]
    row: dict[str, Any] = {
        "steps": summary["steps_completed"],
        "steps_per_second": round(summary["steps_per_second"]),
        "wall_time_s": round(summary["wall_time_s"], 1),
        "stepping_time_s": round(summary["stepping_time_s"], 1),
        # the whole execute() call: start-up, stepping, the recording, metrics and figures
        "execute_s": round(whole_call, 1),
        "orchestrator_stepping_peak_rss_mb": round(summary["stepping_peak_rss_mb"], 1),
        "orchestrator_end_peak_rss_mb": round(summary["peak_rss_mb"], 1),
        # after execute() returned: the summary's metrics and figures included
        "orchestrator_process_peak_rss_mb": round(peak_rss_mb(), 1),
    }
    for name in ("plant", "controller"):
        info = summary["participants"].get(name, {})
        row[f"{name}_peak_rss_mb"] = (round(info["peak_rss_mb"], 1) if "peak_rss_mb" in info
                                      else "(in-process)")
    if first and last:
        row["rate_first_tenth"] = round(sum(first) / len(first))
        row["rate_last_tenth"] = round(sum(last) / len(last))
        row["rate_last_over_first"] = round(row["rate_last_tenth"] / row["rate_first_tenth"], 3)
    return row


def _in_fresh_process(steps: int, in_process: bool, folder: Path) -> dict[str, Any]:
    # A peak RSS is the process's high-water mark since it started: each run gets a fresh
    # interpreter, or the distributed orchestrator's peak would be the in-process run's.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        return pool.submit(soak_one, steps, in_process, folder).result()


def bench_soak(steps: int = 1_000_000, distributed: bool = True) -> dict[str, Any]:
    """The soak run in-process and (unless ``distributed`` is False) distributed, each in a
    process of its own."""
    with tempfile.TemporaryDirectory(prefix="cosim-soak-") as tmp:
        folder = Path(tmp)
        result: dict[str, Any] = {"in_process": _in_fresh_process(steps, True, folder)}
        if distributed:
            result["distributed"] = _in_fresh_process(steps, False, folder)
    return result


def format_table(result: dict[str, Any]) -> str:
    """One row per figure, one column per engine."""
    keys: list[str] = []
    for row in result.values():
        keys.extend(key for key in row if key not in keys)
    width = max(len(key) for key in keys)
    lines = [f"{'':{width}}  " + "  ".join(f"{name:>14}" for name in result)]
    for key in keys:
        lines.append(f"{key:{width}}  " + "  ".join(
            f"{str(row.get(key, '-')):>14}" for row in result.values()))
    return "\n".join(lines)
