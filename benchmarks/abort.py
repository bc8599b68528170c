"""`cosim bench abort`: how long a distributed run takes to end after a participant dies.

A distributed run of the lock-step benchmark's arm is started with `cosim run`; once the
orchestrator's recording.spill holds the records of the wanted number of steps, the
controller is killed with SIGKILL, and the time from the kill to the orchestrator's exit
is measured (noticing the death, telling the others, converting what is left of the
recording, writing summary.json; a run that did not complete does not read its recording
back for metrics or figures).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.lockstep import BENCH_EXPERIMENT
from cosim.messages.recording import SPILL_NAME, read_spill

# channels the bench arm records per step (plant.state, plant.status, controller.command,
# controller.desired and the two consumers' input records); the spill is only read once it
# could hold the records of the steps wanted, at 100 bytes or more each
RECORDS_PER_STEP = 6
# generous: the run must outlast the wait for its controller's death on a loaded machine
_RUN_STEPS = 10_000_000
_PATIENCE_S = 600.0


def _child(parent: int, *words: bytes) -> int | None:
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and all(word in cmdline for word in words):
            return int(entry)
    return None


def _steps_recorded(folder: Path) -> int:
    """Steps whose records both the plant and the controller have handed over."""
    counts = {"plant.state": 0, "controller.command": 0}
    for channel, _k, _data in read_spill(folder / SPILL_NAME):
        if channel in counts:
            counts[channel] += 1
    return min(counts.values())


def abort_after(steps: int, folder: Path) -> dict[str, Any]:
    """Kill the controller once ``steps`` steps are recorded; time the exit."""
    experiment = folder / f"abort-{steps}.toml"
    experiment.write_text(BENCH_EXPERIMENT.format(steps=_RUN_STEPS, mode="lockstep", delay=0))
    out = folder / f"run-{steps}"
    log = folder / f"run-{steps}.stderr"
    with open(log, "w") as stderr:
        orchestrator = subprocess.Popen(
            [sys.executable, "-m", "cosim.orchestrator.cli", "run", str(experiment), "--out",
             str(out), "-q"], stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        deadline = time.monotonic() + _PATIENCE_S
        victim = None
        while time.monotonic() < deadline and orchestrator.poll() is None:
            victim = victim or _child(orchestrator.pid, b"serve", b"controller")
            spill = out / SPILL_NAME
            size = spill.stat().st_size if spill.exists() else 0
            if victim and size > steps * RECORDS_PER_STEP * 100 \
                    and _steps_recorded(out) >= steps:
                break
            time.sleep(0.1)
        else:
            raise RuntimeError(f"the run did not reach {steps} steps: "
                               f"{log.read_text()[-2000:]}")
        killed_at = time.monotonic()
        os.kill(victim, signal.SIGKILL)
        code = orchestrator.wait(timeout=_PATIENCE_S)
        exit_s = time.monotonic() - killed_at
    finally:
        if orchestrator.poll() is None:
            orchestrator.kill()
            orchestrator.wait()
    summary = json.loads((out / "summary.json").read_text())
    return {"steps_wanted": steps, "exit_code": code, "exit_after_kill_s": round(exit_s, 3),
            "last_completed": summary["steps_completed"] - 1, "status": summary["status"],
            "figures_not_drawn": summary.get("figures_not_drawn", {}).get("all", "")}


def bench_abort(steps: tuple[int, ...] = (5_000, 20_000, 50_000)) -> dict[str, Any]:
    """One run per entry of ``steps``, each killed after about that many steps."""
    with tempfile.TemporaryDirectory(prefix="cosim-bench-abort-") as tmp:
        return {"runs": [abort_after(n, Path(tmp)) for n in steps]}


def format_table(result: dict[str, Any]) -> str:
    lines = ["abort benchmark: the controller of a distributed bench-arm run killed "
             "(SIGKILL); time from the kill to the orchestrator's exit",
             f"  {'steps completed':>16s} {'exit after kill':>16s} {'exit code':>10s}"]
    for row in result["runs"]:
        lines.append(f"  {row['last_completed'] + 1:16,d} {row['exit_after_kill_s']:15.2f}s "
                     f"{row['exit_code']:10d}")
    return "\n".join(lines)
