"""The `cosim` command line: run, serve, inspect, study and bench; argument parsing stays here."""

from __future__ import annotations

import argparse
import atexit
import json
import logging
import os
import sys
from pathlib import Path

from cosim.messages.recording import SPILL_NAME
from cosim.orchestrator.runfolder import os_reason
from cosim.services.runtime.params import ExperimentError

log = logging.getLogger("cosim")


def _setup_logging(verbose: bool) -> None:
    # -v is for cosim's own loggers: Zenoh, matplotlib and PIL at DEBUG would bury them.
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    logging.getLogger("cosim").setLevel(logging.DEBUG if verbose else logging.NOTSET)


def _cmd_run(args: argparse.Namespace) -> int:
    from cosim.orchestrator.config import load_experiment
    from cosim.orchestrator.run import execute
    from cosim.orchestrator.runfolder import RunFolderError

    try:
        exp = load_experiment(args.experiment, overrides=args.set or [], seed=args.seed)
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.in_process and args.external:
        print("error: --in-process and --external exclude each other", file=sys.stderr)
        return 2
    if args.tls and args.insecure:
        print("error: --tls and --insecure exclude each other (TLS comes with the run's "
              "credentials)", file=sys.stderr)
        return 2
    if args.mesh and not args.tls:
        print("error: --mesh needs --tls DIR: in a mesh every process is known by its "
              "certificate (docs/security.md)", file=sys.stderr)
        return 2
    if args.mesh and args.in_process:
        print("error: --mesh is for participants in their own processes; --in-process has "
              "no bus", file=sys.stderr)
        return 2
    for warning in exp.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    try:
        code, folder, summary = execute(
            exp, Path(args.out) if args.out else None, in_process=args.in_process,
            external=args.external, listen=args.listen, quiet=args.quiet, force=args.force,
            secure=not args.insecure, tls=Path(args.tls) if args.tls else None,
            mesh=args.mesh,
        )
    except RunFolderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for warning in summary["warnings"][len(exp.warnings):]:
        print(f"warning: {warning}", file=sys.stderr)
    _print_summary(summary, folder.path)
    _FINISHED.append(True)
    return code


def _print_summary(summary: dict, folder: Path) -> None:
    status = summary["status"]
    print(f"run {summary['run_id']}: {status}  "
          f"({summary['steps_completed']}/{summary['steps_total']} steps, "
          f"{summary['steps_per_second']:,.0f} steps/s, {summary['execution']})")
    if summary.get("reason"):
        print(f"  reason: {summary['reason']}")
    if summary.get("overrides"):
        print("  overrides: " + ", ".join(f"{k}={v}" for k, v in summary["overrides"].items()))
    if summary.get("metrics_not_computed"):
        print(f"  metrics: not computed: {summary['metrics_not_computed']}")
    metrics = summary.get("metrics", {})
    for controller, m in metrics.get("tracking", {}).items():
        names = m.get("joints") or [f"q{j + 1}" for j in range(len(m["joint_rmse_rad"]))]
        rmse = ", ".join(f"{n} {v:.3g}" for n, v in zip(names, m["joint_rmse_rad"],
                                                        strict=True))
        line = f"  {controller}: joint RMSE [{rmse}] rad"
        if "ee_rmse_m" in m:
            line += (f", end-effector RMSE {m['ee_rmse_m'] * 1000:.3g} mm "
                     f"(max {m['ee_max_error_m'] * 1000:.3g} mm)")
        elif m.get("ee_not_reported"):
            line += f", no end-effector metric ({m['ee_not_reported']})"
        print(line)
        spring = m.get("spring_deflection")
        if spring:
            values = ", ".join(f"{n} {v:.3g}" for n, v in zip(spring["joints"],
                                                              spring["rms_rad"], strict=True))
            print(f"  {controller}: spring deflection RMS [{values}] rad "
                  "(series elastic actuators, not a tracking error)")
    for channel, m in metrics.get("force", {}).items():
        line = f"  {channel}: force mean {m['mean_n']:.1f} N, RMS {m['rms_n']:.1f} N, " \
            f"max {m['max_n']:.1f} N"
        if "error_rms_n" in m:
            line += f", error vs target RMS {m['error_rms_n']:.1f} N"
        print(line)
    for name, m in metrics.get("prediction", {}).items():
        if m.get("predicted_steps"):
            rmse = ", ".join(f"{v:.3g}" for v in m["rmse_rad"])
            guess = ", ".join(f"{v:.3g}" for v in m["constant_velocity_rmse_rad"])
            print(f"  {name}: one-step prediction RMSE [{rmse}] rad over "
                  f"{m['predicted_steps']} steps (constant-velocity guess [{guess}])")
    for name, m in metrics.get("square_path", {}).items():
        laps = ", ".join(f"lap {lap['lap']} {lap['rms_m'] * 1000:.3g} mm"
                         + ("" if lap["complete"] else " (partial)") for lap in m.get("laps", []))
        if laps:
            print(f"  {name}: end-effector distance from the square, RMS [{laps}]")
    print(f"  run folder: {folder}")


def _cmd_serve(args: argparse.Namespace) -> int:
    from cosim.orchestrator.serve import serve

    code = serve(args.participant, Path(args.experiment), connect=args.connect,
                 listen=args.listen, run_id=args.run_id, timeout=args.timeout,
                 credentials=Path(args.credentials) if args.credentials else None,
                 tls=Path(args.tls) if args.tls else None, insecure=args.insecure,
                 mesh=args.mesh, quiet=args.quiet)
    _FINISHED.append(True)
    return code


def _cmd_router(args: argparse.Namespace) -> int:
    from cosim.services.runtime.router import cli

    return cli(args)


# What `cosim inspect` needs of a summary.json to print it.
_SUMMARY_KEYS = ("status", "run_id", "steps_completed", "steps_total", "steps_per_second",
                 "execution")


def read_summary(path: Path) -> dict:
    """The summary of a run folder (or of its summary.json); ValueError saying why not."""
    summary_path = path / "summary.json" if path.is_dir() else path
    try:
        summary = json.loads(summary_path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        if not path.exists():
            raise ValueError(f"{path} does not exist") from None
        raise ValueError(f"{path} is not a run folder (no summary.json) and holds no run "
                         "folders") from None
    except OSError as err:
        raise ValueError(f"cannot read {summary_path}: {err.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{summary_path} is not a run's summary.json (not JSON text)") from None
    missing = [key for key in _SUMMARY_KEYS if not isinstance(summary, dict) or key not in summary]
    if missing:
        raise ValueError(f"{summary_path} is not a run's summary.json (no "
                         f"{', '.join(missing)})")
    return summary


def _key_metrics(summary: dict) -> str:
    """The one or two figures that tell runs apart in a table of runs."""
    metrics = summary.get("metrics") or {}
    parts = [f"{name}: ee RMSE {m['ee_rmse_m'] * 1000:.3g} mm"
             for name, m in (metrics.get("tracking") or {}).items() if "ee_rmse_m" in m]
    parts += [f"{name}: force RMS {m['rms_n']:.3g} N"
              for name, m in (metrics.get("force") or {}).items() if "rms_n" in m]
    return "; ".join(parts)


def runs_table(folder: Path) -> list[dict[str, str]] | None:
    """One row per run folder directly inside ``folder``; None when it holds none."""
    from cosim.orchestrator.runfolder import MARKERS

    rows = []
    for child in sorted(p for p in folder.iterdir() if p.is_dir()):
        if not any((child / marker).exists() for marker in MARKERS):
            continue
        try:
            s = read_summary(child)
        except ValueError:
            # a run still going, or one whose orchestrator was killed: it has no summary yet
            rows.append({"run": child.name, "experiment": "", "status": "no summary",
                         "steps": "", "metrics": ""})
            continue
        rows.append({"run": child.name, "experiment": str(s.get("experiment", "")),
                     "status": str(s["status"]),
                     "steps": f"{s['steps_completed']}/{s['steps_total']}",
                     "metrics": _key_metrics(s)})
    return rows or None


def _print_table(rows: list[dict[str, str]]) -> None:
    columns = list(rows[0])
    widths = {c: max(len(c), *(len(r[c]) for r in rows)) for c in columns}
    print("  ".join(c.ljust(widths[c]) for c in columns).rstrip())
    for row in rows:
        print("  ".join(row[c].ljust(widths[c]) for c in columns).rstrip())


def _cmd_inspect(args: argparse.Namespace) -> int:
    path = Path(args.run)
    if path.is_dir() and not (path / "summary.json").exists():
        rows = runs_table(path)
        if rows is not None:
            if args.json:
                print(json.dumps(rows, indent=2))
            else:
                _print_table(rows)
            return 0
    try:
        summary = read_summary(path)
    except ValueError as err:
        hint = ""
        if path.is_dir() and (path / SPILL_NAME).exists() and not (
                path / "recording.mcap").exists():
            hint = (f"; the run ended before writing its recording (was its orchestrator "
                    f"killed?): `cosim recover {path}` rebuilds it from {SPILL_NAME}")
        print(f"error: {err}{hint}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    _print_summary(summary, path)
    for name, info in summary.get("participants", {}).items():
        figures = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items()
        )
        print(f"  {name}: {figures}")
    for name, link in summary.get("links", {}).items():
        print(f"  link {name}: {link['from']} -> {link['to']} delay {link['delay_steps']} steps"
              f"{' jitter ' + link['jitter']['dist'] if link.get('jitter') else ''}"
              f"{' drop ' + str(link['drop']) if link.get('drop') else ''}")
    if summary.get("realtime"):
        print(f"  realtime: {summary['realtime']}")
    for warning in summary.get("warnings", []):
        print(f"  warning: {warning}")
    return 0 if summary.get("status") == "completed" else 1


def _cmd_recover(args: argparse.Namespace) -> int:
    from cosim.messages.recording import read_windows, recover_spill

    run = Path(args.run)
    if not (run / SPILL_NAME).is_file():
        print(f"error: {run} holds no {SPILL_NAME} to recover from", file=sys.stderr)
        return 2
    if (run / "recording.mcap").exists():
        print(f"error: {run} already has its recording.mcap; nothing to recover",
              file=sys.stderr)
        return 2
    try:
        written = recover_spill(run)
        topics, count, last = set(), 0, -1
        for window in read_windows(written):
            for channel in window.values():
                topics.add(channel.name)
                count += len(channel)
                last = max(last, int(channel.k.max()))
    except OSError as err:
        print(f"error: cannot write {run / 'recording.mcap'}: {err.strerror or err}",
              file=sys.stderr)
        return 1
    print(f"recovered {written}: {count} messages on {len(topics)} channels, up to step "
          f"{last} (steps after the last report that reached the orchestrator are lost)")
    return 0


def _recorded_run(folder: str) -> Path | None:
    """``folder`` as a run folder with a recording to read; None, once it has said why on
    stderr, when it is not one."""
    run = Path(folder)
    problem = None
    if (run / SPILL_NAME).exists() and not (run / "recording.mcap").exists():
        problem = (f"{run} has no recording.mcap, only {SPILL_NAME}; `cosim recover {run}` "
                   "rebuilds the recording first")
    elif not (run / "recording.mcap").exists() or not (run / "experiment.resolved.toml").exists():
        problem = f"{run} is not a run folder (needs recording.mcap and experiment.resolved.toml)"
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return None
    return run


def _cmd_metrics(args: argparse.Namespace) -> int:
    from cosim.messages.mcapfile import McapFormatError
    from cosim.orchestrator.metrics import recording_metrics
    from cosim.orchestrator.plots import run_experiment
    from cosim.orchestrator.run import store_metrics

    run = _recorded_run(args.run)
    if run is None:
        return 2
    try:
        exp = run_experiment(run)
    except (ExperimentError, OSError, ValueError) as err:
        print(f"error: cannot read the run's experiment: {err}", file=sys.stderr)
        return 2
    summary_path = run / "summary.json"
    summary = None
    if not args.print_only:
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, ValueError) as err:
            summary = err
        if not isinstance(summary, dict):
            print(f"error: {summary_path} is not a run summary ({summary}); `--print-only` "
                  "prints the metrics without it", file=sys.stderr)
            return 1
    try:
        metrics = recording_metrics(exp, run)
    except McapFormatError as err:
        print(f"error: {run / 'recording.mcap'} cannot be read: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"error: cannot read {run / 'recording.mcap'}: {os_reason(err)}", file=sys.stderr)
        return 1
    except Exception as err:  # a metric's own failure: said in one line, no traceback
        print(f"error: computing the metrics of {run} failed: {type(err).__name__}: {err}",
              file=sys.stderr)
        return 1
    print(json.dumps(metrics, indent=2, allow_nan=False, default=str))
    if summary is None:
        return 0
    try:
        store_metrics(run, summary, metrics)
    except OSError as err:
        print(f"error: cannot write {summary_path}: {os_reason(err)}; the metrics above are "
              "not saved", file=sys.stderr)
        return 1
    print(f"wrote the metrics into {summary_path}", file=sys.stderr)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from cosim.messages.mcapfile import McapFormatError
    from cosim.orchestrator.plots import plot_run

    run = _recorded_run(args.run)
    if run is None:
        return 2
    try:
        drawn, skipped = plot_run(run, fmt=args.format, dpi=args.dpi,
                                  out=Path(args.out) if args.out else None)
    except ExperimentError as err:
        print(f"error: cannot read the run's experiment: {err}", file=sys.stderr)
        return 2
    except McapFormatError as err:
        print(f"error: {run / 'recording.mcap'} cannot be read: {err}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else run
    for name in drawn.values():
        print(f"wrote {out / name}")
    for name, why in skipped.items():
        print(f"no {name} figure: {why}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    if args.target == "show":
        return _cmd_study_show(args)
    if args.folder is not None:
        print(f"error: unexpected argument {args.folder!r} (cosim study FILE [options], or "
              "cosim study show DIR)", file=sys.stderr)
        return 2
    from cosim.orchestrator.study import load_study
    from cosim.orchestrator.study_exec import StudyRunner, make_executor
    from cosim.orchestrator.study_report import write_outputs

    try:
        study = load_study(args.target)
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print("error: --workers must be at least 1", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / "studies" / study.name
    try:
        executor = make_executor(args.workers, args.cluster)
    except (RuntimeError, OSError, TimeoutError) as err:
        print(f"error: cannot reach the cluster {args.cluster}: {err}", file=sys.stderr)
        return 2
    cells = len(study.cells())
    print(f"study {study.name}: {cells} cells ({len(study.variants)} variants x "
          f"{cells // max(1, len(study.variants))} grid points)"
          + (", and a stability boundary search" if study.boundary else "")
          + f", {study.execution}, on {executor.description} -> {out}", file=sys.stderr)
    runner = StudyRunner(study, out, executor, keep=args.keep, rerun=args.rerun,
                         retry_failed=args.retry_failed, quiet=args.quiet)
    try:
        outcome = runner.run()
    finally:
        executor.close()
    changed, _ = write_outputs(study, outcome)
    statuses = [r.result.status for r in outcome.rows if r.result is not None]
    print(f"ran {outcome.ran} cell(s), reused {outcome.reused}; {statuses.count('failed')} "
          f"failed, {statuses.count('diverged')} diverged" + ("" if changed else
                                                                 "; nothing new to write"),
          file=sys.stderr)
    print(_short_table((out / "table.md").read_text()), end="")
    print(f"\nstudy folder: {out} (results.csv, table.md, figures/); the whole table: "
          f"cosim study show {out}")
    return 130 if outcome.interrupted else 0


# A study's table longer than this prints its head, orderings, claims and boundary only.
_SHORT_TABLE_LINES = 80


def _short_table(table: str) -> str:
    """table.md, or for a long one the sections that answer the study's questions."""
    if table.count("\n") <= _SHORT_TABLE_LINES:
        return table
    head, *sections = table.split("\n## ")
    keep = [s for s in sections if s.startswith(("Orderings", "Claims", "Stability boundary",
                                                  "Cells that did not complete"))]
    return "\n## ".join([head, *keep]).rstrip() + "\n"


def _cmd_study_show(args: argparse.Namespace) -> int:
    from cosim.orchestrator.study_report import show

    if args.folder is None:
        print("error: cosim study show DIR: name the study folder", file=sys.stderr)
        return 2
    try:
        print(show(Path(args.folder)), end="")
    except FileNotFoundError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


def _cmd_bench_study(args: argparse.Namespace) -> int:
    bench = _import_benchmark("study")
    if bench is None:
        return 2
    logging.getLogger("cosim").setLevel(logging.WARNING)
    _print_figures(bench.bench_study(cells=args.cells, workers=args.workers,
                                     duration=args.duration), args.json)
    return 0


def _cmd_gp_compare(args: argparse.Namespace) -> int:
    from cosim.services.gp.compare import compare, format_table

    png = Path(args.png) if args.png else None
    result = compare(args.seed, png)
    print(json.dumps(result, indent=2, default=str) if args.json else format_table(result))
    if png is not None and not args.json:
        print(f"predictive bands: {png}")
    return 0


def _cmd_gp_train(args: argparse.Namespace) -> int:
    from cosim.messages.recording import load_recording
    from cosim.services.gp.forward import ForwardModel, recording_pairs
    from cosim.services.gp.store import save_model

    run = Path(args.run)
    if not (run / "recording.mcap").exists() and not run.is_file():
        print(f"error: {run} is not a run folder (no recording.mcap)", file=sys.stderr)
        return 2

    def joint_done(done: int, joints: int) -> None:
        print(f"  joint {done}/{joints} trained", file=sys.stderr, flush=True)

    try:
        print(f"reading {run}", file=sys.stderr, flush=True)
        X, Y = recording_pairs(load_recording(run), args.state, args.command,
                               args.command_delay)
        print(f"training on {len(X)} transitions: {Y.shape[1]} joints, {args.experts} "
              "experts each", file=sys.stderr, flush=True)
        model = ForwardModel.fit_pairs(X, Y, experts=args.experts, seed=args.seed,
                                       progress=joint_done)
    except (KeyError, ValueError, OSError) as err:
        print(f"error: cannot train from {run}: {err}", file=sys.stderr)
        return 2
    path = save_model(args.out, model)
    print(f"forward model of {model.n_joints} joints written to {path}")
    return 0


def _cmd_fmu_build(args: argparse.Namespace) -> int:
    from cosim.services.fmu.build import build_fmu

    try:
        path = build_fmu(Path(args.out) if args.out else None, force=args.force)
    except (OSError, RuntimeError) as err:
        print(f"error: building the motor FMU failed: {err}", file=sys.stderr)
        return 1
    print(f"built {path}")
    return 0


# The benchmarks live beside the product in the checkout (benchmarks/), not in the wheel.
DISTRIBUTION = "cosim-workbench"
BENCHMARKS_MISSING = """\
error: `cosim bench` runs the benchmarks/ folder of a cosim-workbench checkout, which is not
part of the installed package, and no checkout was found (looked beside the installed
package, in {cwd} and in its parents). Run it from a checkout:
    git clone <cosim repository> && cd <checkout>
    python3 -m venv .venv && .venv/bin/pip install -e '.[bench]'
    .venv/bin/cosim bench {name}"""
# Where this package was installed from: the checkout itself when the install is editable.
INSTALLED_FROM = Path(__file__).resolve().parents[1]


def _is_checkout(folder: Path) -> bool:
    """Whether ``folder`` is a cosim-workbench source tree holding the benchmarks package."""
    import tomllib

    try:
        project = tomllib.loads((folder / "pyproject.toml").read_text())["project"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return False
    return (project.get("name") == DISTRIBUTION
            and (folder / "benchmarks" / "__init__.py").is_file())


def find_checkout(cwd: Path | None = None) -> Path | None:
    """The checkout whose benchmarks/ `cosim bench` runs: the one this package is installed
    from (an editable install), else ``cwd`` (default: the working directory) or a parent."""
    here = (cwd or Path.cwd()).resolve()
    for folder in (INSTALLED_FROM, here, *here.parents):
        if _is_checkout(folder):
            return folder
    return None


def _import_benchmark(name: str):
    """``benchmarks.<name>`` from the checkout, or None after saying where to run it."""
    import importlib

    checkout = find_checkout()
    if checkout is None:
        print(BENCHMARKS_MISSING.format(cwd=Path.cwd(), name=name), file=sys.stderr)
        return None
    if str(checkout) not in sys.path:
        sys.path.insert(0, str(checkout))
    return importlib.import_module(f"benchmarks.{name}")


def _print_figures(result: dict, as_json: bool) -> None:
    print(json.dumps(result, indent=2, default=str) if as_json else "\n".join(
        f"  {key}: {value}" for key, value in result.items()))


def _cmd_bench_gp(args: argparse.Namespace) -> int:
    bench = _import_benchmark("gp")
    if bench is None:
        return 2
    _print_figures(bench.bench_gp(train_points=args.train_points), args.json)
    return 0


def _cmd_bench_fmu(args: argparse.Namespace) -> int:
    bench = _import_benchmark("fmu")
    if bench is None:
        return 2
    logging.getLogger("cosim").setLevel(logging.WARNING)
    _print_figures(bench.bench_fmu(quick=args.quick), args.json)
    return 0


def _cmd_bench_law(args: argparse.Namespace) -> int:
    bench = _import_benchmark("law")
    if bench is None:
        return 2
    logging.getLogger("cosim").setLevel(logging.WARNING)
    if args.experiment is not None:
        _print_figures(bench.bench_experiment_law(args.experiment, steps=args.steps),
                       args.json)
        return 0
    _print_figures(bench.bench_law(steps=args.steps), args.json)
    return 0


def _table_bench(name: str, args: argparse.Namespace, measure) -> int:
    """Run ``benchmarks.<name>`` through ``measure(module)``; print its table or JSON."""
    bench = _import_benchmark(name)
    if bench is None:
        return 2
    # The runs' own start/stop chatter would bury the table.
    logging.getLogger("cosim").setLevel(logging.WARNING)
    result = measure(bench)
    print(json.dumps(result, indent=2) if args.json else bench.format_table(result))
    return 0


def _cmd_bench_soak(args: argparse.Namespace) -> int:
    return _table_bench("soak", args, lambda bench: bench.bench_soak(
        steps=args.steps, distributed=not args.in_process_only))


def _cmd_bench_abort(args: argparse.Namespace) -> int:
    return _table_bench("abort", args, lambda bench: bench.bench_abort(steps=tuple(args.steps)))


def _cmd_bench_realtime_floor(args: argparse.Namespace) -> int:
    return _table_bench("realtime_floor", args,
                        lambda bench: bench.bench_floor(steps=args.steps))


def _cmd_bench_recording(args: argparse.Namespace) -> int:
    return _table_bench("recording", args,
                        lambda bench: bench.bench_recording(count=args.records))


def _cmd_bench_lockstep(args: argparse.Namespace) -> int:
    bench = _import_benchmark("lockstep")
    if bench is None:
        return 2
    # The runs' own start/stop chatter would bury the table.
    logging.getLogger("cosim").setLevel(logging.WARNING)
    result = bench.bench_lockstep(steps=args.steps, quick=args.quick)
    print(json.dumps(result, indent=2) if args.json else bench.format_table(result))
    for row, reason in result["not_measured"].items():
        print(f"error: the {row} row was not measured: {reason}", file=sys.stderr)
    return 2 if result["not_measured"] else 0


def _sizes(text: str) -> list[int]:
    """``--sizes 2,4,8``: participant counts, each at least 2."""
    try:
        sizes = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sizes takes comma-separated participant counts "
                                         f"such as 2,4,8,16, got {text!r}") from None
    if any(n < 2 for n in sizes):
        raise argparse.ArgumentTypeError(f"--sizes: a shape needs at least 2 participants, "
                                         f"got {text!r}")
    return sizes


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def _cmd_bench_scale(args: argparse.Namespace) -> int:
    bench = _import_benchmark("scale")
    if bench is None:
        return 2
    # The runs' own start/stop chatter would bury the table.
    logging.getLogger("cosim").setLevel(logging.ERROR)
    result = bench.bench_scale(sizes=args.sizes, steps=args.steps, rounds=args.rounds)
    print(json.dumps(result, indent=2) if args.json else bench.format_table(result))
    for row, reason in result["not_measured"].items():
        print(f"error: the {row} rows were not measured: {reason}", file=sys.stderr)
    return 2 if result["not_measured"] else 0


def _version() -> str:
    from importlib import metadata

    try:
        return f"cosim {metadata.version(DISTRIBUTION)}"
    except metadata.PackageNotFoundError:
        return "cosim (not installed: running from a source tree)"


VERBOSE_HELP = "debug logging of cosim's own loggers (not of the libraries it uses)"


def subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """``parser`` and every parser below it, depth first."""
    out = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                out += subparsers(child)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    parser.add_argument("--version", action="version", version=_version(),
                        help="print the installed version and exit")
    parser.add_argument("-v", "--verbose", action="store_true", help=VERBOSE_HELP)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run an experiment file and write a run folder")
    run.add_argument("experiment", help="experiment TOML file")
    run.add_argument("--in-process", action="store_true",
                     help="all participants in this process (same results, faster)")
    run.add_argument("--external", action="store_true",
                     help="wait for participants started with `cosim serve` instead of "
                     "launching them")
    run.add_argument("--listen", help="Zenoh endpoint the orchestrator listens on "
                     "(default: a free port on 127.0.0.1)")
    run.add_argument("--out", help="run folder (default runs/<run id>)")
    run.add_argument("--force", action="store_true",
                     help="reuse a run folder that holds a run: delete the files a run "
                     "writes there first")
    run.add_argument("--seed", type=int, help="override the experiment seed")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a value, e.g. --set links.command.delay=3")
    run.add_argument("--tls", metavar="DIR",
                     help="mutual TLS between the orchestrator and the participants with the "
                     "certificates in DIR (docker/make-test-ca.sh DIR NAMES... makes a test "
                     "set); see docs/security.md")
    run.add_argument("--insecure", action="store_true",
                     help="no credentials, no access control, peer-to-peer links (for "
                     "debugging only: anyone who reaches the endpoint can join or forge; "
                     "docs/security.md)")
    run.add_argument("--mesh", action="store_true",
                     help="with --tls: participants link directly to each other (every "
                     "process listens, every link is mutual TLS, every process enforces "
                     "its own access rules) instead of through the orchestrator; faster "
                     "(docs/security.md)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    run.set_defaults(func=_cmd_run)

    serve = sub.add_parser("serve", help="run one participant (or one [placement] group) "
                           "of an experiment on its own")
    serve.add_argument("participant", help="name of the participant (a [participants.NAME] "
                       "table), or of a [placement] group, which hosts all its members")
    serve.add_argument("--experiment", required=True, help="experiment TOML file")
    serve.add_argument("--connect", required=True, help="orchestrator endpoint, e.g. "
                       "tcp/127.0.0.1:7447")
    serve.add_argument("--listen", default="tcp/127.0.0.1:0",
                       help="endpoint this participant listens on for its peers (--insecure "
                       "and --mesh only: a participant of a secured star accepts no "
                       "connection; with --mesh it is served over tls/ and the host must "
                       "be in the certificate)")
    serve.add_argument("--credentials", metavar="FILE",
                       help="the run's credentials for this participant (the orchestrator "
                       "writes RUN_FOLDER/access/NAME.json and prints its path; default "
                       "$COSIM_CREDENTIALS); waited for up to --timeout")
    serve.add_argument("--tls", metavar="DIR",
                       help="mutual TLS with the certificates in DIR (ca.pem, NAME/cert.pem, "
                       "NAME/key.pem)")
    serve.add_argument("--insecure", action="store_true",
                       help="join a run started with --insecure (no credentials)")
    serve.add_argument("--mesh", action="store_true",
                       help="join a run started with --tls DIR --mesh (needs --tls)")
    serve.add_argument("--run-id", help="join only the run with this id")
    serve.add_argument("--timeout", type=float, default=60.0,
                       help="seconds to wait for the orchestrator")
    serve.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    serve.set_defaults(func=_cmd_serve)

    router = sub.add_parser("router", help="a Zenoh router: the rendezvous of participants "
                            "on several hosts or containers")
    router.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)")
    router.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="endpoint to connect to (repeatable), e.g. another router")
    router.set_defaults(func=_cmd_router)

    inspect = sub.add_parser("inspect", help="print a run's summary, or a table of the runs in "
                             "a folder of run folders")
    inspect.add_argument("run", help="run folder, its summary.json, or a folder of run folders")
    inspect.add_argument("--json", action="store_true", help="print the summary (or the "
                         "table's rows) as JSON")
    inspect.set_defaults(func=_cmd_inspect)

    recover = sub.add_parser("recover", help="rebuild recording.mcap of a run whose "
                             "orchestrator died, from its recording.spill")
    recover.add_argument("run", help="the run folder")
    recover.set_defaults(func=_cmd_recover)

    metrics = sub.add_parser(
        "metrics", help="compute a run's metrics from its recording and save them in its "
        "summary.json (a run that did not complete ends without them)")
    metrics.add_argument("run", help="run folder")
    metrics.add_argument("--print-only", action="store_true",
                         help="print the metrics, leave summary.json as it is")
    metrics.set_defaults(func=_cmd_metrics)

    plot = sub.add_parser("plot", help="redraw a run's figures from its recording")
    plot.add_argument("run", help="run folder")
    plot.add_argument("--format", choices=("png", "pdf", "svg"), default="png",
                      help="file format of the figures (pdf or svg for a paper)")
    plot.add_argument("--dpi", type=int, default=150, help="resolution of png figures")
    plot.add_argument("--out", help="folder for the figures (default: the run folder)")
    plot.set_defaults(func=_cmd_plot)

    study = sub.add_parser(
        "study", help="run a study (variants x a grid of overrides, one run per cell) and "
        "tabulate its metrics; `cosim study show DIR` prints a study's table again",
        description="cosim study FILE [options] runs a study file (docs/studies.md); "
        "cosim study show DIR prints the table of a study folder.")
    study.add_argument("target", metavar="FILE|show", help="study TOML file, or `show`")
    study.add_argument("folder", nargs="?", metavar="DIR",
                       help="with `show`: the study folder")
    study.add_argument("--workers", type=int, help="local worker processes (default: one "
                       "per CPU)")
    study.add_argument("--cluster", metavar="ADDRESS", help="run the cells on a Dask "
                       "distributed cluster, e.g. tcp://127.0.0.1:8786")
    study.add_argument("--out", help="study folder (default runs/studies/<study name>)")
    study.add_argument("--keep", choices=("runs", "summaries"),
                       help="keep every cell's run folder, or only its summary (default: "
                       "the study file's `keep`)")
    study.add_argument("--rerun", action="store_true",
                       help="run every cell again, kept results or not")
    study.add_argument("--retry-failed", action="store_true",
                       help="run the cells kept as failed again")
    study.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    study.set_defaults(func=_cmd_study)

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    lockstep = bench_sub.add_parser("lockstep", help="steps/s of the lock-step core vs "
                                    "raw Zenoh and HELICS")
    lockstep.add_argument("--json", action="store_true", help="print the figures as JSON")
    lockstep.add_argument("--steps", type=int, default=5000,
                          help="steps of each distributed row (default 5000)")
    lockstep.add_argument("--quick", action="store_true", help="fewer steps")
    lockstep.set_defaults(func=_cmd_bench_lockstep)
    scale = bench_sub.add_parser("scale", help="steps/s of chains and stars of N participants, "
                                 "in-process, distributed and in HELICS")
    scale.add_argument("--json", action="store_true", help="print the figures as JSON")
    scale.add_argument("--sizes", type=_sizes, default=[2, 4, 8, 16],
                       help="participant counts, comma-separated (default 2,4,8,16)")
    scale.add_argument("--steps", type=_positive, default=300,
                       help="steps of each distributed and HELICS run (default 300; "
                       "in-process runs 10 times as many)")
    scale.add_argument("--rounds", type=_positive, default=1,
                       help="rounds of every configuration, best one reported (default 1)")
    scale.set_defaults(func=_cmd_bench_scale)
    bench_gp = bench_sub.add_parser("gp", help="GP prediction, online update and training")
    bench_gp.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_gp.add_argument("--train-points", type=int, default=1000,
                          help="points per expert in the training benchmark (10 experts)")
    bench_gp.set_defaults(func=_cmd_bench_gp)

    bench_fmu = bench_sub.add_parser("fmu", help="FMU step cost and the coupled motor-arm "
                                     "loop, in-process and distributed")
    bench_fmu.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_fmu.add_argument("--quick", action="store_true", help="fewer steps")
    bench_fmu.set_defaults(func=_cmd_bench_fmu)
    bench_law = bench_sub.add_parser("law", help="what the controller participant and the law "
                                     "interface add around a law's own arithmetic (µs/step)")
    bench_law.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_law.add_argument("--steps", type=int, default=4000, help="steps per round")
    bench_law.add_argument("--experiment", type=Path, default=None,
                           help="time one step of this experiment's controller law instead "
                                "(with the QP's share for a law that solves one)")
    bench_law.set_defaults(func=_cmd_bench_law)

    bench_study = bench_sub.add_parser("study", help="cells per second of a study on the "
                                       "local pool against a plain loop of the same runs")
    bench_study.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_study.add_argument("--cells", type=int, default=12, help="cells (default 12)")
    bench_study.add_argument("--workers", type=int, default=2,
                             help="pool worker processes (default 2)")
    bench_study.add_argument("--duration", type=float, default=4.0,
                             help="simulated seconds per cell (default 4: the quickstart)")
    bench_study.set_defaults(func=_cmd_bench_study)

    bench_soak = bench_sub.add_parser("soak", help="a long run in-process and distributed: "
                                      "peak memory per process and the rate over time")
    bench_soak.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_soak.add_argument("--steps", type=_positive, default=1_000_000,
                            help="steps of each run (default 10^6)")
    bench_soak.add_argument("--in-process-only", action="store_true",
                            help="skip the distributed run (~5 min at 10^6 steps)")
    bench_soak.set_defaults(func=_cmd_bench_soak)

    bench_abort = bench_sub.add_parser("abort", help="time from a participant's death to the "
                                       "end of a distributed run, after N steps")
    bench_abort.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_abort.add_argument("--steps", type=_positive, nargs="+",
                             default=[5_000, 20_000, 50_000],
                             help="kill the controller after about this many steps, one run "
                                  "each (default 5000 20000 50000)")
    bench_abort.set_defaults(func=_cmd_bench_abort)

    bench_floor = bench_sub.add_parser("realtime-floor", help="overruns of two bare paced "
                                       "1 kHz loops (no cosim), alone and beside a CPU hog")
    bench_floor.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_floor.add_argument("--steps", type=_positive, default=20_000,
                             help="steps of each loop (default 20,000: 20 s a round)")
    bench_floor.set_defaults(func=_cmd_bench_realtime_floor)

    bench_rec = bench_sub.add_parser("recording", help="µs per record to write, verify and "
                                     "read a recording: ours against the mcap package")
    bench_rec.add_argument("--json", action="store_true", help="print the figures as JSON")
    bench_rec.add_argument("--records", type=_positive, default=60_000,
                           help="records written and read per round (default 60,000)")
    bench_rec.set_defaults(func=_cmd_bench_recording)

    fmu = sub.add_parser("fmu", help="the project's actuator FMU")
    fmu_sub = fmu.add_subparsers(dest="fmu", required=True)
    fmu_build = fmu_sub.add_parser("build", help="compile the DC-motor FMU from source")
    fmu_build.add_argument("--out", help="folder for the .fmu (default: the build cache)")
    fmu_build.add_argument("--force", action="store_true", help="rebuild even if cached")
    fmu_build.set_defaults(func=_cmd_fmu_build)

    gp = sub.add_parser("gp", help="Gaussian-process model learning")
    gp_sub = gp.add_subparsers(dest="gp", required=True)
    gp_compare = gp_sub.add_parser("compare", help="NLL of the full GP and four fusions "
                                   "(EIMC paper, Table 3) on a 1-D benchmark")
    gp_compare.add_argument("--seed", type=int, default=0, help="seed of the benchmark data")
    gp_compare.add_argument("--png", default="gp_fusion.png", help="figure of the bands")
    gp_compare.add_argument("--json", action="store_true", help="print the table as JSON")
    gp_compare.set_defaults(func=_cmd_gp_compare)
    gp_train = gp_sub.add_parser("train", help="train a forward model from a run folder")
    gp_train.add_argument("run", help="run folder with recording.mcap")
    gp_train.add_argument("--out", required=True, help="model file to write (.npz)")
    gp_train.add_argument("--experts", type=int, default=5,
                          help="GP experts per joint (default 5)")
    gp_train.add_argument("--seed", type=int, default=0,
                          help="seed of the split into experts (default 0)")
    gp_train.add_argument("--state", default="plant.state", help="state channel")
    gp_train.add_argument("--command", default="controller.command", help="command channel")
    gp_train.add_argument("--command-delay", type=int, default=0,
                          help="steps between a command and the state it acts on")
    gp_train.set_defaults(func=_cmd_gp_train)

    # -v after the subcommand too (`cosim run X -v`); SUPPRESS keeps `cosim -v run X` working.
    for child in subparsers(parser)[1:]:
        if not child._subparsers:
            child.add_argument("-v", "--verbose", action="store_true",
                               default=argparse.SUPPRESS, help=VERBOSE_HELP)
    return parser


# Set by `cosim run` and `cosim serve` once everything they do is on disk or sent: the
# program then runs its exit functions and ends without unloading the interpreter, which
# for MuJoCo's, pinocchio's and SciPy's modules takes 0.2-0.3 s (more on a loaded machine)
# that the end of a failed run would otherwise spend twice, in a participant's exit and in
# the orchestrator's.
_FINISHED: list[bool] = []


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose)
    try:
        code = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `cosim inspect RUN | head`: the reader left; that is not an error of ours.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - stdout for the exit path
        return 0
    if argv is None and _FINISHED:  # the program itself, not a caller of main([...])
        # what is registered to run at exit still runs (logging's flush, the removal of
        # extracted FMUs); only the unloading of the modules is skipped
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
