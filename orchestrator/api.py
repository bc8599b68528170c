"""The Python API: run an experiment from a script or a test and get its outcome as arrays.

    from cosim.orchestrator.api import run

    result = run("experiments/quickstart.toml", set={"links.state.delay": "5ms"}, seed=3)
    assert result.ok, result.reason
    result.metrics["tracking"]["controller"]["ee_rmse_m"]
    result.recording["plant.state"]["q"]          # numpy arrays, one row per step

It is what `cosim run` does (the same validation, the same engines, the same run folder),
with Python values in and out; the pytest fixture `cosim_run` (cosim.orchestrator.pytest_plugin)
runs it into the test's temporary folder.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.messages.recording import Channel, load_recording
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute, save_metrics
from cosim.services.runtime.experiment import Experiment


@dataclass
class RunResult:
    """The outcome of one run: status, summary, metrics, and the recording on demand."""

    exit_code: int
    folder: Path
    summary: dict[str, Any]
    experiment: Experiment
    _recording: dict[str, Channel] | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.exit_code == 0

    @property
    def status(self) -> str:
        return self.summary["status"]

    @property
    def reason(self) -> str:
        return self.summary.get("reason", "")

    @property
    def metrics(self) -> dict[str, Any]:
        """The summary's metrics; a run that did not complete ends without them, and they
        are computed from its recording (and saved in its summary.json) on first use."""
        if "metrics_not_computed" in self.summary and (self.folder / "recording.mcap").exists():
            try:
                save_metrics(self.experiment, self.folder, self.summary)
            except OSError:  # summary.json not writable: the summary here still has them
                pass
        return self.summary.get("metrics", {})

    @property
    def recording(self) -> dict[str, Channel]:
        """Every recorded channel as arrays (loaded once, on first use)."""
        if self._recording is None:
            self._recording = load_recording(self.folder)
        return self._recording


def _toml(value: Any) -> str:
    """A Python value as the TOML value --set reads (tables inline)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml(v)}"
                                for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))  # a basic TOML string has JSON's escapes


def _override(key: str, value: Any) -> str:
    return f"{key}={_toml(value)}"


def run(experiment: str | Path, *, set: Mapping[str, Any] | None = None,  # noqa: A002
        overrides: Iterable[str] = (), seed: int | None = None, in_process: bool = True,
        out: str | Path | None = None, quiet: bool = True, force: bool = False) -> RunResult:
    """Run an experiment file; ``set`` maps keys to Python values (``{"links.state.delay":
    3}``), ``overrides`` takes `--set`-style strings. In-process by default (the same values
    as distributed, faster); ``in_process=False`` starts every participant as a process.
    Raises ExperimentError (every problem with its key path) before anything runs."""
    items = [*overrides, *(_override(k, v) for k, v in (set or {}).items())]
    exp = load_experiment(experiment, overrides=items, seed=seed)
    code, folder, summary = execute(exp, Path(out) if out is not None else None,
                                    in_process=in_process, quiet=quiet, force=force)
    return RunResult(code, folder.path, summary, exp)
