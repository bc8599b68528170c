"""One run from start to run folder: resolve, execute (in-process or distributed), summarise."""

from __future__ import annotations

import json
import logging
import os
import secrets
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim import messages
from cosim.messages.recording import (
    REALTIME_CHUNK_BYTES,
    SPILL_NAME,
    RecordingWriter,
    read_windows,
    recorded_rows,
)
from cosim.orchestrator import inprocess
from cosim.orchestrator.config import Experiment, to_toml
from cosim.orchestrator.metrics import (
    RunMetrics,
    controller_settings,
    overrides_of,
    recording_metrics,
)
from cosim.orchestrator.outcome import DiskWriteError, RunOutcome, print_failure
from cosim.orchestrator.plots import ThinnedRecording, draw_figures, figure_stride
from cosim.orchestrator.progress import Progress
from cosim.orchestrator.runfolder import RunFolder, RunFolderError, os_reason, verify_recording
from cosim.services.runtime.memory import peak_rss_mb, release_memory

log = logging.getLogger("cosim.run")

_PACKAGES = ("cosim", "eclipse-zenoh", "mujoco", "pin", "proxsuite", "fmpy", "numpy", "msgpack",
             "mcap")


def package_versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_commit() -> str:
    """The commit of the cosim source tree (with '+dirty' for local changes), or 'unknown'."""
    here = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def new_run_id(exp: Experiment) -> str:
    return f"{exp.name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def resolved_toml(exp: Experiment, run_id: str, mode: str) -> str:
    """The experiment as run (after --set and --seed), with what it resolved to."""
    resolved = {
        "run_id": run_id,
        "execution": mode,
        "steps": exp.steps,
        "dt": exp.dt,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "versions": package_versions(),
        "links": {
            name: {"delay_steps": link.delay_steps, "delay": link.delay_note or "0 steps"}
            for name, link in exp.links.items()
        },
    }
    raw = dict(exp.raw)
    raw.pop("resolved", None)
    header = (f"# Resolved experiment of run {run_id} (from {exp.source}).\n"
              "# The [resolved] table is written by cosim and ignored when read back.\n")
    return header + to_toml({**raw, "resolved": resolved}) + "\n"


def run_warnings(outcome: RunOutcome) -> list[str]:
    """What the run itself shows was not what was asked for (a real-time run that overran)."""
    overruns = outcome.realtime.get("overruns", 0)
    if not overruns:
        return []
    lag = outcome.realtime.get("max_lag_s", 0.0)
    return [f"real time overran: {overruns} steps finished more than one step late "
            f"(largest lag {lag * 1000:.3g} ms)"]


def summarise(exp: Experiment, outcome: RunOutcome, folder: RunFolder, run_id: str,
              execution: str) -> dict[str, Any]:
    completed = outcome.last_completed + 1
    stepping = 0.0
    if outcome.stepping_started_at:
        end = outcome.stepping_finished_at or outcome.finished_at
        stepping = end - outcome.stepping_started_at
    summary: dict[str, Any] = {
        "status": outcome.status,
        "reason": outcome.reason,
        "failed_participant": outcome.failed_participant,
        "run_id": run_id,
        "experiment": exp.name,
        "source": exp.source,
        "execution": execution,
        "mode": exp.mode,
        "seed": exp.seed,
        "dt": exp.dt,
        "steps_total": exp.steps,
        "steps_completed": completed,
        "last_completed_step": outcome.last_completed,
        "wall_time_s": outcome.finished_at - outcome.started_at,
        "stepping_time_s": stepping,
        "steps_per_second": completed / stepping if stepping > 0 else 0.0,
        # this process's (the whole run's in-process; each participant reports its own):
        # while stepping, and over the whole run, reading back the metrics and figures
        "stepping_peak_rss_mb": outcome.stepping_peak_rss_mb,
        "peak_rss_mb": peak_rss_mb(),
        # the rate over time, every 4096 steps: [seconds since stepping began, steps done]
        "pace": [[round(t, 4), k] for t, k in outcome.pace],
        "aborted_at": outcome.aborted_at or None,
        "participants": outcome.participants,
        "links": {
            name: {
                "from": link.key, "to": f"{link.dst}.{link.dst_port}",
                "delay_steps": link.delay_steps,
                "jitter": None if link.jitter is None else {
                    "dist": link.jitter.dist, **dict(link.jitter.params),
                    **({"values": list(link.jitter.values)} if link.jitter.values else {}),
                },
                "drop": link.drop,
            }
            for name, link in exp.links.items()
        },
        "notes": [*exp.notes, *outcome.notes],
        "rejected_messages": outcome.rejected,
        "overrides": overrides_of(exp),
        "controllers": controller_settings(exp),
    }
    if exp.events:
        summary["events"] = [
            {"index": e.index, "target": e.target, "change": e.describe(),
             "step": e.step, "time_s": e.step * exp.dt,
             "applied": e.step <= outcome.last_completed}
            for e in sorted(exp.events, key=lambda e: (e.step, e.index))]
    if outcome.realtime:
        summary["realtime"] = outcome.realtime
    summary["warnings"] = [*exp.warnings, *run_warnings(outcome)]
    metrics: dict[str, Any] = {}
    if not folder.recording.exists():
        summary["figures_not_drawn"] = {"all": "nothing was recorded (no recording.mcap)"}
    elif not outcome.ok:
        # Reading the recording back takes a time that grows with the run; a run that
        # failed ends at once, and its metrics and figures are one command away.
        summary["metrics_not_computed"] = (
            f"the run did not complete ({outcome.status}); `cosim metrics {folder.path}` "
            "computes them from what was recorded")
        summary["figures_not_drawn"] = {
            "all": f"the run did not complete ({outcome.status}); `cosim plot "
                   f"{folder.path}` draws its figures from what was recorded"}
    else:
        metrics, channels, stride, unread = _read_back(exp, folder.recording)
        if unread:
            summary["figures_not_drawn"] = {"all": unread}
        else:
            _figures(exp, channels, stride, folder, summary)
    summary["metrics"] = metrics
    summary["peak_rss_mb"] = peak_rss_mb()  # the metrics and figures included
    text = json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n"
    try:
        folder.summary.write_text(text)
    except OSError as err:
        # The summary is still printed and returned; the reason says where it is missing.
        folder.summary.unlink(missing_ok=True)
        print(f"error: cannot write {folder.summary}: {os_reason(err)}", file=sys.stderr,
              flush=True)
    return summary


def save_metrics(exp: Experiment, folder: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """Compute the metrics of a run folder's recording (a run that did not complete ends
    without them) into ``summary`` and write it to the folder's summary.json; returns the
    metrics. Raises McapFormatError for an unreadable recording, OSError when summary.json
    cannot be written (``summary`` holds the metrics either way)."""
    metrics = recording_metrics(exp, Path(folder))
    store_metrics(Path(folder), summary, metrics)
    return metrics


def store_metrics(folder: Path, summary: dict[str, Any], metrics: dict[str, Any]) -> None:
    """Put ``metrics`` into ``summary`` and write it as the folder's summary.json, whole or
    not at all (OSError)."""
    summary.pop("metrics_not_computed", None)
    summary["metrics"] = metrics
    path = Path(folder) / "summary.json"
    partial = path.with_name(path.name + ".part")
    try:
        partial.write_text(json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n")
        partial.replace(path)
    except OSError:
        partial.unlink(missing_ok=True)
        raise


def record_events(exp: Experiment, recorder: RecordingWriter, last_completed: int) -> None:
    """Channel ``events``: every scenario event that took effect, at its step.

    Both engines apply an event at the same step boundary (the runtime's step core), so the
    experiment alone says what happened when; the recording keeps it beside the data.
    """
    for event in sorted(exp.events, key=lambda e: (e.step, e.index)):
        if event.step <= last_completed:
            recorder.add("events", event.step,
                         messages.Event(event.index, event.target, event.describe()))


def _read_back(exp: Experiment, recording: Path
               ) -> tuple[dict[str, Any], dict[str, Any] | None, int, str]:
    """One pass over a completed run's recording, window by window: (metrics, the channels
    thinned for its figures or None without figures, their stride, why the figures cannot
    be drawn or ""). A failure in the metrics or in the thinning costs only that part; none
    costs the run folder."""
    metrics: dict[str, Any] = {}
    run_metrics: RunMetrics | None = RunMetrics(exp)
    thinned: ThinnedRecording | None = None
    stride, unread = 1, ""
    try:
        stride = figure_stride(recorded_rows(recording))
        thinned = ThinnedRecording(exp, stride) if exp.recording.plot else None
        for window in read_windows(recording):
            if run_metrics is not None:
                try:
                    run_metrics.feed(window)
                except Exception as err:  # a metric's bug must not cost the figures
                    log.exception("computing metrics failed")
                    metrics["error"] = f"{type(err).__name__}: {err}"
                    run_metrics = None
            if thinned is not None:
                try:
                    thinned.feed(window)
                except Exception as err:
                    log.exception("thinning the recording for the figures failed")
                    unread = f"{type(err).__name__}: {err}"
                    thinned = None
    except Exception as err:  # the recording itself does not read back
        log.exception("reading the recording back failed")
        return {"error": f"{type(err).__name__}: {err}"}, None, stride, \
            f"the recording could not be read ({type(err).__name__}: {err})"
    if run_metrics is not None:
        try:
            metrics = run_metrics.result()
        except Exception as err:
            log.exception("computing metrics failed")
            metrics = {"error": f"{type(err).__name__}: {err}"}
    channels = None
    if thinned is not None:
        try:
            channels = thinned.result()
        except Exception as err:
            log.exception("thinning the recording for the figures failed")
            unread = f"{type(err).__name__}: {err}"
    return metrics, channels, stride, unread


def _figures(exp: Experiment, channels: dict[str, Any] | None, stride: int,
             folder: RunFolder, summary: dict[str, Any]) -> None:
    """Draw the run's figures (the drawing `cosim plot` does) from its recording thinned to
    every ``stride``-th step, and say in the summary which were drawn and why the others
    were not."""
    if not exp.recording.plot:
        summary["figures_not_drawn"] = {"all": "recording.plot = false"}
        return
    if channels is None:
        summary["figures_not_drawn"] = {"all": "the recording could not be read"}
        return
    try:
        drawn, skipped = draw_figures(exp, channels, folder.path, stride=stride)
    except Exception as err:  # a figure must never cost the user the run folder
        log.exception("drawing figures failed")
        summary["figures_not_drawn"] = {"all": f"{type(err).__name__}: {err}"}
        return
    summary["figures"] = drawn
    summary["figures_not_drawn"] = skipped
    if stride > 1:
        summary["figures_step_stride"] = stride
    # The names earlier summaries used for the two figures they had.
    if "tracking" in drawn:
        summary["plot"] = drawn["tracking"]
    if "forces" in drawn:
        summary["force_plot"] = drawn["forces"]


def execute(exp: Experiment, out_dir: Path | None, *, in_process: bool = False,
            external: bool = False, listen: str | None = None, quiet: bool = False,
            run_id: str | None = None, force: bool = False, secure: bool = True,
            tls: Path | None = None, mesh: bool = False,
            ) -> tuple[int, RunFolder, dict[str, Any]]:
    """Run ``exp``; returns (exit code, run folder, summary). Exit 0 = completed.

    Raises RunFolderError, before anything runs, when the folder holds a run (and not
    ``force``), is in use by another run or does not look like a run folder.
    """
    run_id = run_id or new_run_id(exp)
    folder = RunFolder(Path(out_dir) if out_dir else Path("runs") / run_id)
    folder.claim(force=force)
    log.debug("run %s: run folder %s claimed%s", run_id, folder.path,
              " (cleared with --force)" if force else "")
    try:
        return _execute(exp, folder, run_id, in_process=in_process, external=external,
                        listen=listen, quiet=quiet, secure=secure, tls=tls, mesh=mesh)
    finally:
        folder.release()


def _execute(exp: Experiment, folder: RunFolder, run_id: str, *, in_process: bool,
             external: bool, listen: str | None, quiet: bool, secure: bool = True,
             tls: Path | None = None, mesh: bool = False,
             ) -> tuple[int, RunFolder, dict[str, Any]]:
    execution = "in_process" if in_process else ("external" if external else "processes")
    try:
        folder.resolved.write_text(resolved_toml(exp, run_id, execution))
        recorder = RecordingWriter(folder.recording, exp.dt,
                                   {"run_id": run_id, "experiment": exp.name,
                                    "dt": repr(exp.dt)},
                                   chunk_bytes=REALTIME_CHUNK_BYTES
                                   if in_process and exp.mode == "realtime" else None)
        if not in_process:
            (folder.path / "logs").mkdir(exist_ok=True)
    except OSError as err:  # nothing has run yet: refused like any unusable folder
        raise RunFolderError(f"cannot write to the run folder {folder.path}: "
                             f"{os_reason(err)}; choose another --out") from None
    progress = Progress(exp.steps, enabled=not quiet)
    written = True
    outcome = RunOutcome()
    try:
        if in_process:
            outcome = _in_process(exp, recorder, progress, folder, run_id)
        else:
            from cosim.orchestrator.distributed import Orchestrator

            orch = Orchestrator(exp, run_id, recorder, folder.path, progress=progress,
                                external=external, listen=listen, secure=secure, tls=tls,
                                mesh=mesh)
            outcome = orch.run()
            del orch  # its buffers and session, before the recording is read back
        record_events(exp, recorder, outcome.last_completed)
    except DiskWriteError as err:
        # The disk filled up or went away under the run: what was computed is lost from
        # here on, but the run still ends with its reason, and summary.json if it fits.
        outcome = err.outcome
        _fail_on_write(outcome, err.what, err.error)
        written = False
    finally:
        progress.finish()
        began = time.monotonic()
        try:
            recorder.close()
        except OSError as err:
            if written:
                _fail_on_write(outcome, folder.recording.name + ".part", err)
            written = False
    closed = time.monotonic()
    spill = folder.path / SPILL_NAME
    problem = verify_recording(folder.recording, recorder.count) if written else ""
    log.debug("end: the recording's last records written in %.3f s, verified in %.3f s",
              closed - began, time.monotonic() - closed)
    if problem:
        if spill.exists():
            problem += (f"; {SPILL_NAME} is kept: move recording.mcap aside and `cosim "
                        f"recover {folder.path}` rebuilds the recording from it")
        _fail_on_recording(outcome, problem)
    elif written:
        # recording.mcap reads back complete: the crash-safety copy has done its job
        spill.unlink(missing_ok=True)
    began = time.monotonic()
    release_memory()
    summary = summarise(exp, outcome, folder, run_id, execution)
    log.debug("end: the summary took %.3f s", time.monotonic() - began)
    if outcome.ok:
        return 0, folder, summary
    return (130 if outcome.status == "interrupted" else 1), folder, summary


def _fail_on_write(outcome: RunOutcome, what: str, error: OSError) -> None:
    """The run failed because a file of it could not be written (full disk, lost mount)."""
    earlier = f" (before that the run was {outcome.status}: {outcome.reason})" \
        if outcome.status != "completed" and outcome.reason else ""
    outcome.status = "failed"
    outcome.reason = (f"cannot write {what}: {os_reason(error)}; the recording is incomplete "
                      f"(last step completed by every participant: {outcome.last_completed})"
                      + earlier)
    print(f"run failed: {outcome.reason}", file=sys.stderr, flush=True)


def _fail_on_recording(outcome: RunOutcome, problem: str) -> None:
    """A run whose recording cannot be read back has failed, whatever else happened."""
    earlier = f" (before that the run was {outcome.status}: {outcome.reason})" \
        if outcome.status != "completed" and outcome.reason else ""
    outcome.status = "failed"
    outcome.reason = problem + earlier
    print(f"run failed: {outcome.reason}", file=sys.stderr, flush=True)


def _in_process(exp: Experiment, recorder: RecordingWriter, progress: Progress,
                folder: RunFolder, run_id: str) -> RunOutcome:
    records: list[tuple[str, int, Any]] = []
    # the recording streams to disk as the run goes: memory does not grow with its length
    run = inprocess.InProcessRun(exp, records, progress, sink=recorder)

    def on_hang(run_: inprocess.InProcessRun, name: str, k: int, limit: float) -> None:
        # The main thread is stuck inside a participant: save everything up to the last
        # completed step from this thread, then end the process with a failure code.
        outcome = run_.outcome
        outcome.abort(f"participant {name!r} stopped stepping: busy in step {k} of its own "
                      f"code for {limit:g} s, over step_compute_limit = {limit:g} s (last "
                      f"completed step {run_.last_completed}). Raise step_compute_limit if one "
                      "step is meant to compute that long", participant=name)
        outcome.last_completed = run_.last_completed
        outcome.finished_at = time.time()
        print_failure(outcome.reason, outcome.last_completed)
        recorder.add_many(run_.recorded(upto=run_.last_completed))
        record_events(exp, recorder, run_.last_completed)
        recorder.close()
        summarise(exp, outcome, folder, run_id, "in_process")
        logging.shutdown()
        sys.stderr.flush()
        os._exit(1)

    inprocess.hang_handler = on_hang
    outcome = run.run()
    if run.write_error is not None:
        raise DiskWriteError(recorder.path.name + ".part", run.write_error, outcome)
    try:
        run.flush()
    except inprocess.RecordingSinkFailed as failed:
        raise DiskWriteError(recorder.path.name + ".part", failed.error, outcome) from None
    if outcome.status != "completed":
        print_failure(outcome.reason, outcome.last_completed)
    return outcome
