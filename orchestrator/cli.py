"""The `cosim` command line: run, serve, inspect and bench; argument parsing stays here."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from services.runtime.params import ExperimentError

log = logging.getLogger("cosim")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from orchestrator.config import load_experiment
    from orchestrator.run import execute

    try:
        exp = load_experiment(args.experiment, overrides=args.set or [], seed=args.seed)
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.in_process and args.external:
        print("error: --in-process and --external exclude each other", file=sys.stderr)
        return 2
    code, folder, summary = execute(
        exp, Path(args.out) if args.out else None, in_process=args.in_process,
        external=args.external, listen=args.listen, quiet=args.quiet,
    )
    _print_summary(summary, folder.path)
    return code


def _print_summary(summary: dict, folder: Path) -> None:
    status = summary["status"]
    print(f"run {summary['run_id']}: {status}  "
          f"({summary['steps_completed']}/{summary['steps_total']} steps, "
          f"{summary['steps_per_second']:,.0f} steps/s, {summary['execution']})")
    if summary.get("reason"):
        print(f"  reason: {summary['reason']}")
    for controller, m in summary.get("metrics", {}).get("tracking", {}).items():
        rmse = ", ".join(f"{v:.3g}" for v in m["joint_rmse_rad"])
        print(f"  {controller}: joint RMSE [{rmse}] rad, end-effector RMSE "
              f"{m['ee_rmse_m'] * 1000:.3g} mm (max {m['ee_max_error_m'] * 1000:.3g} mm)")
    for channel, m in summary.get("metrics", {}).get("force", {}).items():
        line = f"  {channel}: force mean {m['mean_n']:.1f} N, RMS {m['rms_n']:.1f} N, " \
            f"max {m['max_n']:.1f} N"
        if "error_rms_n" in m:
            line += f", error vs target RMS {m['error_rms_n']:.1f} N"
        print(line)
    for name, m in summary.get("metrics", {}).get("prediction", {}).items():
        if m.get("predicted_steps"):
            rmse = ", ".join(f"{v:.3g}" for v in m["rmse_rad"])
            guess = ", ".join(f"{v:.3g}" for v in m["constant_velocity_rmse_rad"])
            print(f"  {name}: one-step prediction RMSE [{rmse}] rad over "
                  f"{m['predicted_steps']} steps (constant-velocity guess [{guess}])")
    print(f"  run folder: {folder}")


def _cmd_serve(args: argparse.Namespace) -> int:
    from services.runtime.node import serve

    return serve(args.participant, Path(args.experiment), connect=args.connect,
                 listen=args.listen, run_id=args.run_id, timeout=args.timeout)


def _cmd_router(args: argparse.Namespace) -> int:
    from services.runtime.router import cli

    return cli(args)


def _cmd_inspect(args: argparse.Namespace) -> int:
    path = Path(args.run)
    summary_path = path / "summary.json" if path.is_dir() else path
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        print(f"error: cannot read {summary_path}: {err}", file=sys.stderr)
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
    return 0 if summary.get("status") == "completed" else 1


def _cmd_gp_compare(args: argparse.Namespace) -> int:
    from services.gp.compare import compare, format_table

    png = Path(args.png) if args.png else None
    result = compare(args.seed, png)
    print(json.dumps(result, indent=2, default=str) if args.json else format_table(result))
    if png is not None and not args.json:
        print(f"predictive bands: {png}")
    return 0


def _cmd_gp_train(args: argparse.Namespace) -> int:
    from services.gp.forward import ForwardModel
    from services.gp.store import save_model

    run = Path(args.run)
    if not (run / "recording.mcap").exists() and not run.is_file():
        print(f"error: {run} is not a run folder (no recording.mcap)", file=sys.stderr)
        return 2
    try:
        model = ForwardModel.from_recording(run, state=args.state, command=args.command,
                                            command_delay=args.command_delay,
                                            experts=args.experts, seed=args.seed)
    except (KeyError, ValueError) as err:
        print(f"error: cannot train from {run}: {err}", file=sys.stderr)
        return 2
    path = save_model(args.out, model)
    print(f"forward model of {model.n_joints} joints written to {path}")
    return 0


def _cmd_bench_gp(args: argparse.Namespace) -> int:
    from services.gp.bench import bench_gp

    result = bench_gp(train_points=args.train_points)
    print(json.dumps(result, indent=2, default=str) if args.json else "\n".join(
        f"  {key}: {value}" for key, value in result.items()))
    return 0


def _cmd_fmu_build(args: argparse.Namespace) -> int:
    from services.fmu.build import build_fmu

    try:
        path = build_fmu(Path(args.out) if args.out else None, force=args.force)
    except (OSError, RuntimeError) as err:
        print(f"error: building the motor FMU failed: {err}", file=sys.stderr)
        return 1
    print(f"built {path}")
    return 0


def _cmd_bench_fmu(args: argparse.Namespace) -> int:
    from services.fmu.bench import bench_fmu

    logging.getLogger("cosim").setLevel(logging.WARNING)
    result = bench_fmu(quick=args.quick)
    print(json.dumps(result, indent=2, default=str) if args.json else "\n".join(
        f"  {key}: {value}" for key, value in result.items()))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from orchestrator.bench import bench_lockstep

    # The runs' own start/stop chatter would bury the table.
    logging.getLogger("cosim").setLevel(logging.WARNING)
    result = bench_lockstep(steps=args.steps, quick=args.quick)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        from orchestrator.bench import format_table

        print(format_table(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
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
    run.add_argument("--seed", type=int, help="override the experiment seed")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a value, e.g. --set links.command.delay=3")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    run.set_defaults(func=_cmd_run)

    serve = sub.add_parser("serve", help="run one participant of an experiment on its own")
    serve.add_argument("participant")
    serve.add_argument("--experiment", required=True, help="experiment TOML file")
    serve.add_argument("--connect", required=True, help="orchestrator endpoint, e.g. "
                       "tcp/127.0.0.1:7447")
    serve.add_argument("--listen", default="tcp/127.0.0.1:0",
                       help="endpoint this participant listens on for its peers")
    serve.add_argument("--run-id", help="join only the run with this id")
    serve.add_argument("--timeout", type=float, default=60.0,
                       help="seconds to wait for the orchestrator")
    serve.set_defaults(func=_cmd_serve)

    router = sub.add_parser("router", help="a Zenoh router: the rendezvous of participants "
                            "on several hosts or containers")
    router.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)")
    router.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="endpoint to connect to (repeatable), e.g. another router")
    router.set_defaults(func=_cmd_router)

    inspect = sub.add_parser("inspect", help="print a run's summary")
    inspect.add_argument("run", help="run folder")
    inspect.add_argument("--json", action="store_true")
    inspect.set_defaults(func=_cmd_inspect)

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    lockstep = bench_sub.add_parser("lockstep", help="steps/s of the lock-step core vs "
                                    "raw Zenoh and HELICS")
    lockstep.add_argument("--json", action="store_true")
    lockstep.add_argument("--steps", type=int, default=5000)
    lockstep.add_argument("--quick", action="store_true", help="fewer steps")
    lockstep.set_defaults(func=_cmd_bench)
    bench_gp = bench_sub.add_parser("gp", help="GP prediction, online update and training")
    bench_gp.add_argument("--json", action="store_true")
    bench_gp.add_argument("--train-points", type=int, default=1000,
                          help="points per expert in the training benchmark (10 experts)")
    bench_gp.set_defaults(func=_cmd_bench_gp)

    bench_fmu = bench_sub.add_parser("fmu", help="FMU step cost and the coupled motor-arm "
                                     "loop, in-process and distributed")
    bench_fmu.add_argument("--json", action="store_true")
    bench_fmu.add_argument("--quick", action="store_true")
    bench_fmu.set_defaults(func=_cmd_bench_fmu)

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
    gp_compare.add_argument("--seed", type=int, default=0)
    gp_compare.add_argument("--png", default="gp_fusion.png", help="figure of the bands")
    gp_compare.add_argument("--json", action="store_true")
    gp_compare.set_defaults(func=_cmd_gp_compare)
    gp_train = gp_sub.add_parser("train", help="train a forward model from a run folder")
    gp_train.add_argument("run", help="run folder with recording.mcap")
    gp_train.add_argument("--out", required=True, help="model file to write (.npz)")
    gp_train.add_argument("--experts", type=int, default=5)
    gp_train.add_argument("--seed", type=int, default=0)
    gp_train.add_argument("--state", default="plant.state", help="state channel")
    gp_train.add_argument("--command", default="controller.command", help="command channel")
    gp_train.add_argument("--command-delay", type=int, default=0,
                          help="steps between a command and the state it acts on")
    gp_train.set_defaults(func=_cmd_gp_train)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `cosim inspect RUN | head`: the reader left; that is not an error of ours.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - stdout for the exit path
        return 0


if __name__ == "__main__":
    sys.exit(main())
