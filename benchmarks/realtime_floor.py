"""`cosim bench realtime-floor`: how often bare paced loops overrun on this machine, no cosim.

Two Python processes each pace a loop on the wall clock (step k may start at t0 + k·T, then
``work`` seconds of busy arithmetic, then the lag of its end behind t0 + (k + 1)·T is kept),
first alone, then with a CPU-bound process beside them. An overrun is a step that ended more
than one period late, as in a real-time run's summary. It is the floor a distributed
real-time run stands on: its participants and the orchestrator are three processes wanting
CPU, and on two cores the OS scheduler's time slices alone make steps late.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

LOOPS = 2
_PATIENCE = 600.0


def paced_loop(steps: int, period: float, work: float, start_at: float) -> list[float]:
    """The lags (s) of ``steps`` paced steps of ``work`` s each, from wall time ``start_at``."""
    t0 = time.monotonic() + (start_at - time.time())
    lags = []
    x = 0
    for k in range(steps):
        start = t0 + k * period
        while (remaining := start - time.monotonic()) > 0:
            time.sleep(min(remaining, 0.005))
        until = time.monotonic() + work
        while time.monotonic() < until:
            x += 1
        lags.append(time.monotonic() - (t0 + (k + 1) * period))
    return lags


def _round(steps: int, period: float, work: float, hog: bool) -> list[dict[str, float]]:
    start_at = time.time() + 1.0  # every loop has started by then
    code = ("import json, sys; from benchmarks.realtime_floor import paced_loop; "
            f"print(json.dumps(paced_loop({steps}, {period!r}, {work!r}, {start_at!r})))")
    env = dict(os.environ)  # the loops import this module from the same checkout
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[1]),
                                                      env.get("PYTHONPATH", "")]))
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env=env) for _ in range(LOOPS)]
    hogger = None
    if hog:
        seconds = 1.0 + steps * period + 1.0
        hogger = subprocess.Popen([sys.executable, "-c", "import time\nt = time.monotonic() + "
                                   f"{seconds!r}\nwhile time.monotonic() < t: pass"])
    try:
        outputs = [proc.communicate(timeout=_PATIENCE)[0] for proc in procs]
    finally:
        for proc in [*procs, *([hogger] if hogger else [])]:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    rows = []
    for out in outputs:
        lags = np.array(json.loads(out))
        rows.append({"steps": int(lags.size),
                     "overruns": int(np.count_nonzero(lags > period)),
                     "lag_p99_ms": float(np.quantile(lags, 0.99) * 1e3),
                     "max_lag_ms": float(lags.max() * 1e3)})
    return rows


def bench_floor(steps: int = 20_000, period: float = 0.001, work: float = 0.0003
                ) -> dict[str, Any]:
    """Both rounds: the loops alone, and beside one CPU-bound process."""
    return {"steps": steps, "period_s": period, "work_s": work,
            "alone": _round(steps, period, work, hog=False),
            "beside_a_cpu_hog": _round(steps, period, work, hog=True)}


def format_table(result: dict[str, Any]) -> str:
    lines = [f"{LOOPS} paced loops, {result['steps']} steps of {result['period_s'] * 1e3:g} ms "
             f"with {result['work_s'] * 1e3:g} ms of work each",
             f"{'round':<18} {'loop':>4} {'overruns':>9} {'share':>8} {'p99 lag':>9} "
             f"{'max lag':>9}"]
    for name in ("alone", "beside_a_cpu_hog"):
        for i, row in enumerate(result[name]):
            share = row["overruns"] / row["steps"] * 100
            lines.append(f"{name:<18} {i:>4} {row['overruns']:>9} {share:>7.3f}% "
                         f"{row['lag_p99_ms']:>7.2f}ms {row['max_lag_ms']:>7.2f}ms")
    return "\n".join(lines)
