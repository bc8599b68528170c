"""Running a study: one cell per run on a local process pool or a Dask cluster, resumable."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import io
import json
import logging
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.orchestrator import measures
from cosim.orchestrator.study import (
    _COLUMN,
    MEASURES,
    UNIT_SCALE,
    UNITS,
    Cell,
    MetricSpec,
    Study,
    read_experiment,
)

log = logging.getLogger("cosim.study")

CELL_FILE = "cell.json"
# Files of a run folder a `keep = "summaries"` study deletes once the cell is measured.
_BULKY = ("recording.mcap", "recording.spill")


# --------------------------------------------------------------------------- one cell


@dataclass(frozen=True)
class CellTask:
    """What a worker needs to run one cell: plain data, picklable for a pool or a cluster."""

    id: str
    hash: str
    folder: str
    experiment: str
    settings: tuple[tuple[str, Any], ...]
    execution: str
    keep: str
    metrics: tuple[MetricSpec, ...]
    variant: str = ""


@dataclass
class CellResult:
    """A cell's outcome: status (completed | diverged | failed; interrupted is not kept),
    the reason, and one value per metric column."""

    id: str
    hash: str
    status: str
    reason: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    run_status: str = ""
    wall_time_s: float = 0.0
    summary: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "hash": self.hash, "status": self.status, "reason": self.reason,
                "metrics": {k: _json_float(v) for k, v in self.metrics.items()},
                "run_status": self.run_status, "wall_time_s": self.wall_time_s}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> CellResult:
        return cls(id=data["id"], hash=data["hash"], status=data["status"],
                   reason=data.get("reason", ""),
                   metrics={k: (math.nan if v is None else float(v))
                            for k, v in data.get("metrics", {}).items()},
                   run_status=data.get("run_status", ""),
                   wall_time_s=float(data.get("wall_time_s", 0.0)))


def _json_float(value: float) -> float | str | None:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def run_cell(task: CellTask) -> CellResult:
    """Run one cell into its folder and measure it. Never raises for the cell's own sake:
    an error is a failed cell, with the reason."""
    from cosim.orchestrator.config import apply_settings, parse_experiment
    from cosim.orchestrator.run import execute

    started = time.perf_counter()
    folder = Path(task.folder)
    # What a run prints (a failure, its last step) goes to the cell's log, not the terminal
    # of the study: the study's table has every cell's status and reason.
    printed = io.StringIO()
    try:
        raw = apply_settings(read_experiment(Path(task.experiment)), task.settings)
        exp = parse_experiment(raw, base_dir=Path(task.experiment).parent,
                               source=task.experiment)
        with contextlib.redirect_stderr(printed):
            code, _, summary = execute(exp, folder, in_process=task.execution == "in-process",
                                       quiet=True, force=True)
        if printed.getvalue():
            (folder / "cell.log").write_text(printed.getvalue())
    except KeyboardInterrupt:
        return CellResult(task.id, task.hash, "interrupted", "interrupted (Ctrl-C)")
    except Exception as err:  # a cell's error is its result, never the study's end
        log.debug("cell %s raised", task.id, exc_info=True)
        return CellResult(task.id, task.hash, "failed", f"{type(err).__name__}: {err}",
                          wall_time_s=time.perf_counter() - started,
                          summary=None)
    run_status = summary.get("status", "")
    if run_status == "interrupted":
        return CellResult(task.id, task.hash, "interrupted", summary.get("reason", ""))
    if "metrics_not_computed" in summary and (folder / "recording.mcap").exists():
        # A run that did not complete ends without its metrics; a study still tabulates
        # what its failed cells recorded (their status says they failed).
        from cosim.orchestrator.run import save_metrics

        try:
            save_metrics(exp, folder, summary)
        except Exception as err:  # the cell stays failed; its metrics columns say why
            log.warning("cell %s: its metrics could not be computed: %s", task.id, err)
    values, notes = measure_cell(task.metrics, summary, folder, exp.dt, task.variant)
    status, reason = "completed", ""
    if code != 0 or run_status != "completed":
        status, reason = "failed", summary.get("reason", "") or f"run {run_status}"
    else:
        diverged = diverged_reason(task.metrics, values)
        if diverged:
            status, reason = "diverged", diverged
    if notes:
        reason = "; ".join([r for r in (reason,) if r] + notes)
    if task.keep == "summaries":
        for name in _BULKY:
            (folder / name).unlink(missing_ok=True)
    return CellResult(task.id, task.hash, status, reason, values, run_status,
                      time.perf_counter() - started, summary)


def diverged_reason(metrics: Sequence[MetricSpec], values: Mapping[str, float]) -> str:
    """Why a cell counts as diverged (a metric non-finite or above its ``diverged_above``)."""
    for metric in metrics:
        if metric.diverged_above is None:
            continue
        for column, value in values.items():
            if column != metric.name and not column.startswith(metric.name + "["):
                continue
            if not math.isfinite(value):
                return f"{column} is not finite (diverged_above = {metric.diverged_above:g})"
            if value > metric.diverged_above:
                return f"{column} = {value:.6g} above diverged_above = {metric.diverged_above:g}"
    return ""


# --------------------------------------------------------------------------- metrics


def measure_cell(metrics: Sequence[MetricSpec], summary: Mapping[str, Any], folder: Path,
                 dt: float, variant: str = "") -> tuple[dict[str, float], list[str]]:
    """Every metric column of a cell, and a note for each metric that could not be taken
    (its columns are NaN then). A metric restricted to some variants is left empty, without
    a note, on the others."""
    values: dict[str, float] = {}
    notes: list[str] = []
    recording = None
    for metric in metrics:
        if metric.variants and variant not in metric.variants:
            values[metric.name] = math.nan
            continue
        try:
            if metric.summary:
                raw = summary_value(summary, metric.summary)
                result = _convert(np.asarray(raw, dtype=float), metric.unit) * metric.scale
            else:
                if recording is None:
                    from cosim.messages.recording import load_recording

                    recording = load_recording(folder)
                result = measure_value(metric, recording, dt) * metric.scale
            values.update(reduce_columns(metric, result))
        except (KeyError, ValueError, TypeError, OSError, IndexError) as err:
            message = err.args[0] if isinstance(err, KeyError) and err.args else err
            notes.append(f"metric {metric.name}: {message}")
            values[metric.name] = math.nan
    return values, notes


def summary_value(summary: Mapping[str, Any], path: str) -> Any:
    """The value at a dotted path of summary.json (list entries by index: a.0.b)."""
    node: Any = summary
    walked = []
    for part in path.split("."):
        walked.append(part)
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            here = sorted(node) if isinstance(node, Mapping) else []
            raise KeyError(f"summary.json has no {'.'.join(walked)}"
                           + (f" (there: {', '.join(here)})" if here else ""))
    if node is None:
        raise ValueError(f"summary.json {path} is null (not finite)")
    return node


def _convert(values: np.ndarray, unit: str) -> np.ndarray:
    if not unit:
        return values
    convert = UNITS[unit][1]
    if convert is not None:
        return np.asarray(convert(values), dtype=float)
    return values * UNIT_SCALE[unit]


def _series(recording: Mapping[str, Any], channel: str, column: str) -> tuple[np.ndarray,
                                                                                np.ndarray]:
    """(steps, values) of ``channel:column`` from a loaded recording."""
    if channel not in recording:
        raise KeyError(f"the recording has no channel {channel!r}; channels: "
                       f"{', '.join(sorted(recording))}")
    data = recording[channel]
    if column in data:
        # a column named as it is spelled (a NamedVector's "s[0]" or "E_elec[1]")
        return np.asarray(data.k), np.asarray(data[column], dtype=float)
    match = _COLUMN.match(column)
    assert match is not None  # checked when the study was read
    values = np.asarray(data[match.group("field")], dtype=float)
    if match.group("index") is not None:
        index = int(match.group("index"))
        if values.ndim != 2 or index >= values.shape[1]:
            raise ValueError(f"{channel}:{column}: index {index} is out of range for shape "
                             f"{values.shape}")
        values = values[:, index]
    if match.group("bars"):
        values = np.linalg.norm(values.reshape(values.shape[0], -1), axis=1)
    return np.asarray(data.k), values


def series_of(recording: Mapping[str, Any], channel: str, column: str) -> tuple[np.ndarray,
                                                                                 np.ndarray]:
    """(steps, values) of ``channel:column`` from a loaded recording (study figures)."""
    return _series(recording, channel, column)


def measure_value(metric: MetricSpec, recording: Mapping[str, Any], dt: float) -> np.ndarray:
    """A measure of orchestrator/measures.py applied to the recorded series it names."""
    raw = {arg: _series(recording, channel, column) for arg, channel, column in metric.series}
    common = None
    for k, _ in raw.values():
        common = k if common is None else np.intersect1d(common, k)
    if common is None or common.size == 0:
        raise ValueError("the series share no step")
    series = {}
    for arg, (k, values) in raw.items():
        index = np.searchsorted(k, common)
        series[arg] = _convert(values[index], metric.unit)
    t = common * dt
    params = dict(metric.params)
    window = {"start": metric.start, "end": metric.end}
    info = MEASURES[metric.measure]
    if metric.measure == "error_stats":
        error = series["error"] if "error" in series else series["desired"] - series["actual"]
        result: Any = measures.error_stats(t, error, pooled=metric.pool, **params, **window)
    elif metric.measure == "force_error":
        std_of = params.pop("std_of", "abs")
        target = series["target"] if "target" in series else params["target"]
        tw, error = measures.force_error(t, series["force"], target, **window)
        result = measures.error_stats(tw, error, pooled=metric.pool, std_of=std_of)
    elif metric.measure == "reaching":
        if "desired" in series:
            series["error"] = series.pop("desired") - series.pop("actual")
        result = measures.reaching(t, **series, **params, **window)
    else:
        function = getattr(measures, metric.measure)
        result = function(t, **series, **params, **window)
    if info["stats"] is not None:
        result = getattr(result, metric.stat)
        if result is None:
            raise ValueError(f"{metric.measure} gives no {metric.stat} for these inputs")
    return np.asarray(result, dtype=float)


def reduce_columns(metric: MetricSpec, value: np.ndarray) -> dict[str, float]:
    """One column (mean/max/min over the axes) or one per axis (``each``: name[i])."""
    value = np.asarray(value, dtype=float).reshape(-1)
    if value.size == 0:
        raise ValueError("the metric has no value")
    if metric.reduce == "each" and value.size > 1:
        return {f"{metric.name}[{i}]": float(v) for i, v in enumerate(value)}
    if value.size == 1:
        return {metric.name: float(value[0])}
    reduce = {"mean": np.mean, "max": np.max, "min": np.min, "each": np.mean}[metric.reduce]
    return {metric.name: float(reduce(value))}


# --------------------------------------------------------------------------- executors


class CellExecutor(ABC):
    """Where cells run: submit a task, get a future with ``result()``, wait on several."""

    description = ""

    @abstractmethod
    def submit(self, task: CellTask) -> Any: ...

    @abstractmethod
    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]: ...

    @abstractmethod
    def close(self, abandon: bool = False) -> None: ...

    @property
    @abstractmethod
    def workers(self) -> int: ...


def _worker_init() -> None:
    # Ctrl-C is the study's to handle: it cancels what is queued and lets running cells end.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    # A failed cell is in the study's table with its reason: no traceback on the terminal.
    logging.getLogger("cosim").setLevel(logging.CRITICAL)


class LocalPool(CellExecutor):
    """A pool of worker processes on this machine (spawned: no inherited threads or locks)."""

    def __init__(self, workers: int | None = None) -> None:
        self._workers = max(1, workers or os.cpu_count() or 1)
        self._pool = self._new_pool()
        self.description = f"local pool of {self._workers} worker process(es)"

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self._workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init)

    @property
    def workers(self) -> int:
        return self._workers

    def submit(self, task: CellTask) -> cf.Future:
        try:
            return self._pool.submit(run_cell, task)
        except BrokenProcessPool:
            # A worker died (a cell ended its process): the cells it took down are reported
            # failed and not kept; the study goes on with a new pool.
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(run_cell, task)

    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]:
        return cf.as_completed(list(futures))

    def close(self, abandon: bool = False) -> None:
        if abandon:
            # Our own worker processes, by pid: a running cell is left unfinished (its folder
            # has no cell.json, so the next run of the study runs it again).
            processes = list(getattr(self._pool, "_processes", {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                if process.is_alive():
                    process.terminate()
            for process in processes:
                process.join(timeout=10)
            return
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster(CellExecutor):
    """A Dask distributed cluster (``dask scheduler`` and ``dask worker`` processes, anywhere):
    each cell is one task. Workers need cosim installed and, to keep run folders, the study
    folder on a shared filesystem (results come back to this process either way)."""

    def __init__(self, address: str, timeout: float = 30.0) -> None:
        try:
            from distributed import Client
        except ImportError as err:
            raise RuntimeError("--cluster needs dask.distributed: pip install "
                               "'cosim-workbench[cluster]' (or 'dask[distributed]')") from err
        self._client = Client(address, timeout=timeout, set_as_default=False)
        self._futures: list[Any] = []
        self.description = f"Dask cluster at {address}"

    @property
    def workers(self) -> int:
        return max(1, sum(self._client.nthreads().values()))

    def submit(self, task: CellTask) -> Any:
        # pure=False: a cell is a run with side effects (its folder), never deduplicated.
        future = self._client.submit(run_cell, task, pure=False, retries=0)
        self._futures.append(future)
        return future

    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        return iter(as_completed(list(futures), loop=self._client.loop))

    def close(self, abandon: bool = False) -> None:
        if self._client.status == "closed":
            return
        if abandon:
            # Queued cells are dropped; a running one finishes on its worker unkept.
            self._client.cancel([f for f in self._futures if not f.done()])
        self._client.close()


class InlineExecutor(CellExecutor):
    """Runs each cell in this process when it is submitted (tests, debugging)."""

    description = "this process"

    @property
    def workers(self) -> int:
        return 1

    def submit(self, task: CellTask) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(run_cell(task))
        except BaseException as err:  # noqa: BLE001 - handed to whoever waits on it
            future.set_exception(err)
        return future

    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]:
        return iter(list(futures))

    def close(self, abandon: bool = False) -> None:
        return None


# --------------------------------------------------------------------------- progress


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


class StudyProgress:
    """Cells done, failed, diverged and the ETA on stderr: one updating line on a terminal,
    a line at most every second else (and always the last)."""

    def __init__(self, total: int, reused: int, enabled: bool = True) -> None:
        self.total = total
        self.reused = reused
        self.done = 0
        self.failed = 0
        self.diverged = 0
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.started = time.perf_counter()
        self.last = 0.0
        self.lock = threading.Lock()

    def add(self, n: int) -> None:
        with self.lock:
            self.total += n

    def update(self, result: CellResult | None = None, *, reused: bool = False) -> None:
        with self.lock:
            if reused:
                self.reused += 1
            elif result is not None:
                self.done += 1
            if result is not None:
                self.failed += result.status == "failed"
                self.diverged += result.status == "diverged"
            self._draw(final=False)

    def line(self) -> str:
        finished = self.reused + self.done
        elapsed = time.perf_counter() - self.started
        left = self.total - finished
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = left / rate if rate > 0 else (0.0 if left == 0 else math.inf)
        return (f"cells {finished}/{self.total} done ({self.reused} reused), "
                f"{self.failed} failed, {self.diverged} diverged, "
                f"{rate:.2f} cells/s, ETA {_clock(eta)}")

    def _draw(self, final: bool) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not final and now - self.last < (0.2 if self.tty else 1.0):
            return
        self.last = now
        if self.tty:
            sys.stderr.write("\r" + self.line().ljust(100) + ("\n" if final else ""))
        else:
            sys.stderr.write(self.line() + "\n")
        sys.stderr.flush()

    def finish(self) -> None:
        with self.lock:
            self._draw(final=True)


# --------------------------------------------------------------------------- the study


@dataclass
class Row:
    """A cell in the study's tables: where it is and what it gave."""

    cell: Cell
    result: CellResult | None      # None: not run (the study was interrupted)


@dataclass
class BoundaryRow:
    variant: str
    value: str | None              # largest passing value's label (None: even the first fails)
    number: float | None
    evaluations: list[tuple[str, bool, CellResult]]


@dataclass
class StudyOutcome:
    rows: list[Row]
    boundaries: list[BoundaryRow]
    ran: int
    reused: int
    interrupted: bool
    out: Path


def find_results(out: Path) -> dict[str, tuple[Path, CellResult]]:
    """Every kept cell result under ``out/cells``, by hash."""
    found: dict[str, tuple[Path, CellResult]] = {}
    cells = out / "cells"
    if not cells.is_dir():
        return found
    for path in sorted(cells.glob(f"*/{CELL_FILE}")):
        try:
            result = CellResult.from_json(json.loads(path.read_text()))
        except (OSError, ValueError, KeyError, TypeError):
            continue  # a cell.json half written when its study was killed: run it again
        found.setdefault(result.hash, (path.parent, result))
    return found


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


class StudyRunner:
    """Runs a study's cells (and its boundary searches) on an executor, reusing every cell
    whose result is kept with the same hash."""

    def __init__(self, study: Study, out: Path, executor: CellExecutor, *,
                 keep: str | None = None, rerun: bool = False, retry_failed: bool = False,
                 quiet: bool = False) -> None:
        self.study = study
        self.out = Path(out)
        self.executor = executor
        self.keep = keep or study.keep
        self.rerun = rerun
        self.retry_failed = retry_failed
        self.quiet = quiet
        self.known = {} if rerun else find_results(self.out)
        self.lock = threading.Lock()
        self.progress: StudyProgress | None = None
        self.ran = 0
        self.reused = 0
        self.interrupted = False

    def reusable(self, cell: Cell) -> CellResult | None:
        entry = self.known.get(cell.hash)
        if entry is None:
            return None
        result = entry[1]
        if result.status == "failed" and self.retry_failed:
            return None
        return result

    def task(self, cell: Cell) -> CellTask:
        return CellTask(id=cell.id, hash=cell.hash, folder=str((self.out / "cells" /
                                                               cell.id).resolve()),
                        experiment=str(cell.experiment), settings=cell.settings,
                        execution=self.study.execution, keep=self.keep,
                        metrics=tuple(self.study.metrics.values()), variant=cell.variant)

    def record(self, cell: Cell, result: CellResult) -> None:
        """Keep a finished cell: its cell.json (and its summary when the worker's filesystem
        was not this one's)."""
        folder = self.out / "cells" / cell.id
        folder.mkdir(parents=True, exist_ok=True)
        if result.summary is not None and not (folder / "summary.json").exists():
            _write_atomic(folder / "summary.json",
                          json.dumps(result.summary, indent=2, default=str) + "\n")
        data = result.to_json() | {"variant": cell.variant, "point": dict(cell.point)}
        _write_atomic(folder / CELL_FILE, json.dumps(data, indent=2) + "\n")
        with self.lock:
            self.known[cell.hash] = (folder, result)

    def _finished(self, cell: Cell, future: Any) -> CellResult:
        try:
            result = future.result()
        except cf.CancelledError:
            return CellResult(cell.id, cell.hash, "interrupted", "cancelled")
        except Exception as err:  # the worker itself died or the cluster lost the task
            detail = "".join(traceback.format_exception_only(type(err), err)).strip()
            return CellResult(cell.id, cell.hash, "lost", f"the worker running it failed: "
                              f"{detail}")
        return result

    def _settle(self, cell: Cell, result: CellResult) -> CellResult:
        if result.status in ("completed", "diverged", "failed"):
            self.record(cell, result)
        elif result.status == "lost":
            # Not kept: a lost worker is the machine's fault, not the cell's; the next run
            # of the study runs the cell again.
            result.status = "failed"
        if self.progress is not None:
            self.progress.update(result)
        return result

    def run(self) -> StudyOutcome:
        self.out.mkdir(parents=True, exist_ok=True)
        cells = self.study.cells()
        results: dict[str, CellResult] = {}
        pending = []
        for cell in cells:
            result = self.reusable(cell)
            if result is not None:
                results[cell.id] = result
            else:
                pending.append(cell)
        self.reused = len(results)
        self.progress = StudyProgress(len(cells), self.reused, enabled=not self.quiet)
        # the kept cells' statuses count in the progress line like the ones run now
        self.progress.failed = sum(r.status == "failed" for r in results.values())
        self.progress.diverged = sum(r.status == "diverged" for r in results.values())
        boundaries: list[BoundaryRow] = []
        # A few cells per worker in flight, the rest queued here: a worker that dies takes
        # only the cells it had with it, and each of those is tried once more.
        queue = deque((cell, 0) for cell in pending)
        inflight: dict[Any, tuple[Cell, int]] = {}
        limit = max(2, 2 * self.executor.workers)
        try:
            self.progress.update()
            while queue or inflight:
                while queue and len(inflight) < limit:
                    cell, attempt = queue.popleft()
                    inflight[self.executor.submit(self.task(cell))] = (cell, attempt)
                future = next(iter(self.executor.as_completed(list(inflight))))
                cell, attempt = inflight.pop(future)
                result = self._finished(cell, future)
                if result.status == "lost" and attempt == 0:
                    queue.append((cell, 1))
                    continue
                results[cell.id] = self._settle(cell, result)
                self.ran += 1
            if self.study.boundary is not None:
                boundaries = self.boundaries()
        except KeyboardInterrupt:
            self.interrupted = True
            if self.progress is not None:
                self.progress.finish()
            print(f"interrupted: {len(inflight) + len(queue)} cell(s) not finished are not "
                  "kept; the completed cells are, and the next run of the study starts "
                  "from them",
                  file=sys.stderr, flush=True)
            self.executor.close(abandon=True)
        else:
            self.progress.finish()
        rows = [Row(cell, results.get(cell.id)) for cell in cells]
        return StudyOutcome(rows, boundaries, self.ran, self.reused, self.interrupted,
                            self.out)

    # -- stability boundary ------------------------------------------------------------

    def evaluate(self, cell: Cell) -> CellResult:
        """A boundary cell's result: reused when kept, else run now (from a search thread)."""
        result = self.reusable(cell)
        if result is not None:
            with self.lock:
                self.reused += 1
            if self.progress is not None:
                self.progress.add(1)
                self.progress.update(result, reused=True)
            return result
        if self.progress is not None:
            self.progress.add(1)
        future = self.executor.submit(self.task(cell))
        result = self._settle(cell, self._finished(cell, future))
        with self.lock:
            self.ran += 1
        return result

    def boundaries(self) -> list[BoundaryRow]:
        """Per variant, the largest value of the boundary key that passes the criterion, by
        bisection on its step grid; the variants' searches run side by side."""
        boundary = self.study.boundary
        assert boundary is not None
        levels = boundary.levels
        rows: dict[str, BoundaryRow] = {}
        errors: list[BaseException] = []

        def search(vname: str) -> None:
            evaluations: list[tuple[str, bool, CellResult]] = []

            def criterion(index: int) -> bool:
                cell = self.study.boundary_cell(vname, levels[index])
                result = self.evaluate(cell)
                passed = boundary.criterion.passes(result.status, result.metrics)
                evaluations.append((levels[index].label, passed, result))
                return passed

            try:
                found = measures.largest_passing(criterion, list(range(len(levels))))
            except BaseException as err:  # noqa: BLE001 - reported by the caller
                errors.append(err)
                return
            level = None if found.value is None else levels[found.value]
            rows[vname] = BoundaryRow(vname, None if level is None else level.label,
                                      None if level is None else level.number, evaluations)

        threads = [threading.Thread(target=search, args=(v,), name=f"boundary-{v}",
                                    daemon=True) for v in boundary.variants]
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():
                thread.join(timeout=0.2)  # a short join keeps Ctrl-C reaching this thread
        if errors:
            raise errors[0]
        return [rows[v] for v in boundary.variants if v in rows]


# --------------------------------------------------------------------------- results.csv


def metric_columns(study: Study, rows: Sequence[Row | CellResult | None]) -> list[str]:
    """The metric columns in the study's order, entries of ``reduce = each`` expanded."""
    results = [r.result if isinstance(r, Row) else r for r in rows]
    results = [r for r in results if r is not None]
    columns: list[str] = []
    for name in study.metrics:
        seen = sorted({c for r in results for c in r.metrics if c.startswith(name + "[")},
                      key=lambda c: int(c[len(name) + 1:-1]))
        has_plain = any(name in r.metrics for r in results)
        columns += ([name] if has_plain or not seen else []) + seen
    return columns


def _csv_value(value: float | None) -> str:
    if value is None:
        return ""
    return repr(float(value))


def results_csv(study: Study, rows: Sequence[Row]) -> str:
    """One row per cell: cell, variant, the grid values, status, reason, every metric."""
    columns = metric_columns(study, rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["cell", "variant", *(a.name for a in study.axes), "status", "reason",
                     *columns])
    for row in rows:
        point = dict(row.cell.point)
        result = row.result
        status = result.status if result is not None else "not run"
        reason = result.reason if result is not None else ""
        values = [_csv_value(result.metrics.get(c)) if result is not None else ""
                  for c in columns]
        writer.writerow([row.cell.id, row.cell.variant, *(point[a.name] for a in study.axes),
                         status, reason, *values])
    return buffer.getvalue()


def boundary_csv(study: Study, boundaries: Sequence[BoundaryRow]) -> str:
    """One row per boundary evaluation, in the order the bisection made them."""
    assert study.boundary is not None
    names = metric_columns(study, [r for row in boundaries for _, _, r in row.evaluations])
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["variant", study.boundary.key, "passed", "status", "reason", *names])
    for row in boundaries:
        for label, passed, result in row.evaluations:
            writer.writerow([row.variant, label, "yes" if passed else "no", result.status,
                             result.reason, *(_csv_value(result.metrics.get(n))
                                              for n in names)])
    return buffer.getvalue()


def make_executor(workers: int | None, cluster: str | None) -> CellExecutor:
    if cluster:
        return DaskCluster(cluster)
    return LocalPool(workers)

