"""`cosim bench scale`: steps/s of chains and stars of N participants, cosim and HELICS.

Shapes (``baselines.shape_links``): a chain is the loop hub -> r1 -> ... -> r{N-1} -> hub,
a star is hub -> ri -> hub for each of N - 1 relays. The participants are the bench-only
relay kind (benchmarks/relay.py), which forwards a state and computes nothing, so the
figures are what the runtime costs. Delay 0: every link has zero delay, so one step is N
hops in sequence in a chain and N - 1 round trips from the hub in a star. Delay 1: the
links into the relays carry one step of delay (the links into the hub none), so every
participant can work on its step while its source works on the next.

Every configuration runs in-process, distributed (one process per participant, Zenoh on
loopback; the secured star, and the secured mesh of ``--tls --mesh``) and in HELICS,
interleaved in one sitting; steps per second are over the stepping phase only. The ratios
are what carry over to another machine.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from benchmarks import baselines, relay
from benchmarks.lockstep import HELICS_INSTALL, joint_state_payload, make_test_certificates
from cosim.orchestrator.config import load_experiment_text
from cosim.orchestrator.run import execute

log = logging.getLogger("cosim.bench")

SHAPES = ("chain", "star")
DELAYS = (0, 1)
SIZES = (2, 4, 8, 16)
ENGINES = ("in_process", "distributed", "mesh", "helics")
# In-process steps are far cheaper: run more of them so the figure is not start-up noise.
IN_PROCESS_FACTOR = 10


def experiment_text(shape: str, n: int, delay: int, steps: int) -> str:
    """The experiment file of one shape: a hub and N - 1 relays of the relay kind."""
    sources = baselines.shape_links(shape, n)
    lines = [f'name = "bench-scale-{shape}-{n}-d{delay}"', "dt = 0.001", f"steps = {steps}",
             "seed = 7", 'mode = "lockstep"', "", "[recording]", "plot = false", ""]
    hub_inputs = len(sources["hub"])
    lines += ["[participants.hub]", f'kind = "{relay.REFERENCE}"', "hub = true",
              f"inputs = {hub_inputs}", ""]
    for name in sources:
        if name != "hub":
            lines += [f"[participants.{name}]", f'kind = "{relay.REFERENCE}"', ""]
    for name, reads in sources.items():
        for i, src in enumerate(reads):
            port = f"in{i}" if name == "hub" else "in"
            lines += [f"[links.{src}_{name}]", f'from = "{src}.out"', f'to = "{name}.{port}"',
                      f"delay = {0 if name == 'hub' else delay}", ""]
    return "\n".join(lines)


@contextlib.contextmanager
def checkout_on_pythonpath() -> Iterator[None]:
    """Participant processes import the relay kind from the checkout, as the bench does."""
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(baselines.CHECKOUT), *filter(None, [before])])
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def _cosim_rate(base: Path, shape: str, n: int, delay: int, steps: int,
                in_process: bool, mesh_tls: Path | None = None) -> float:
    text = experiment_text(shape, n, delay, steps)
    engine = "inproc" if in_process else ("mesh" if mesh_tls else "dist")
    label = f"{shape}-{n}-d{delay}-{engine}"
    path = base / f"{label}.toml"  # participant processes read the file too
    path.write_text(text)
    exp = load_experiment_text(text, base_dir=base, source=str(path))
    out = Path(tempfile.mkdtemp(prefix=f"{label}-", dir=base))
    code, _folder, summary = execute(exp, out / "run", in_process=in_process, quiet=True,
                                     tls=mesh_tls, mesh=mesh_tls is not None)
    if code != 0:
        raise RuntimeError(f"bench run {label} failed: {summary['reason']}")
    return float(summary["steps_per_second"])


def _check_arguments(sizes: Sequence[int], steps: int, rounds: int) -> None:
    if not sizes or any(not isinstance(n, int) or n < 2 for n in sizes):
        raise ValueError(f"sizes must be participant counts >= 2, got {list(sizes)!r}")
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")


def bench_scale(sizes: Sequence[int] = SIZES, steps: int = 300,
                rounds: int = 1) -> dict[str, Any]:
    """Steps per second per shape, delay, size and engine, and the ratios between engines.

    ``steps`` is the length of a distributed and a HELICS run; in-process runs are
    IN_PROCESS_FACTOR times longer. Each configuration runs ``rounds`` times, interleaved
    with the others; the best round is reported and every round is kept in ``samples``.
    """
    _check_arguments(sizes, steps, rounds)
    payload = joint_state_payload()
    samples: dict[str, list[float]] = {}
    not_measured: dict[str, str] = {}
    configs = [(shape, delay, n) for shape in SHAPES for delay in DELAYS for n in sizes]
    with tempfile.TemporaryDirectory(prefix="cosim-bench-scale-") as tmp, \
            checkout_on_pythonpath():
        base = Path(tmp)
        tls = base / "tls"
        names = ["hub", *(f"r{i}" for i in range(1, max(sizes)))]
        why = make_test_certificates(tls, names)
        if why is not None:
            not_measured["mesh"] = why
            log.warning("mesh rows not measured: %s", why)
        for _ in range(rounds):
            for shape, delay, n in configs:
                key = f"{shape}/d{delay}/{n}"
                samples.setdefault(f"in_process/{key}", []).append(_cosim_rate(
                    base, shape, n, delay, steps * IN_PROCESS_FACTOR, in_process=True))
                samples.setdefault(f"distributed/{key}", []).append(_cosim_rate(
                    base, shape, n, delay, steps, in_process=False))
                if "mesh" not in not_measured:
                    samples.setdefault(f"mesh/{key}", []).append(_cosim_rate(
                        base, shape, n, delay, steps, in_process=False, mesh_tls=tls))
                if "helics" in not_measured:
                    continue
                try:
                    rate = baselines.helics_shape(shape, n, delay, steps, payload)
                except ImportError as err:
                    not_measured["helics"] = f"helics is not installed ({err}); {HELICS_INSTALL}"
                    log.warning("HELICS rows not measured: %s", not_measured["helics"])
                    continue
                samples.setdefault(f"helics/{key}", []).append(rate)
    rows = []
    for shape, delay, n in configs:
        key = f"{shape}/d{delay}/{n}"
        row: dict[str, Any] = {"shape": shape, "delay": delay, "n": n}
        for engine in ENGINES:
            values = samples.get(f"{engine}/{key}")
            row[engine] = max(values) if values else None
        row["distributed_over_helics"] = (row["distributed"] / row["helics"]
                                          if row["helics"] else None)
        row["in_process_over_distributed"] = row["in_process"] / row["distributed"]
        row["mesh_over_distributed"] = (row["mesh"] / row["distributed"]
                                        if row["mesh"] else None)
        rows.append(row)
    return {"steps": steps, "in_process_steps": steps * IN_PROCESS_FACTOR, "rounds": rounds,
            "sizes": list(sizes), "rows": rows, "samples": samples,
            "not_measured": not_measured}


def _figure(value: float | None, width: int = 10) -> str:
    return f"{'-':>{width}s}" if value is None else f"{value:{width},.0f}"


def _ratio(value: float | None) -> str:
    # three significant digits: a ratio of a stalled run must not print as 0.00
    return f"{'-':>7s}" if value is None else f"{value:7.3g}"


def format_table(result: dict[str, Any]) -> str:
    """The rows of ``bench_scale`` as an aligned table, one line per shape, delay and N."""
    lines = [f"scale benchmark: relay participants, {result['steps']} steps distributed and "
             f"HELICS, {result['in_process_steps']} in-process, best of {result['rounds']}",
             f"{'shape':6s} {'delay':>5s} {'N':>3s} {'in-process':>10s} {'distributed':>11s} "
             f"{'mesh':>10s} {'HELICS':>10s} {'dist/HELICS':>11s} {'inproc/dist':>11s} "
             f"{'mesh/dist':>9s}   steps/s (distributed: the secured star; mesh: --tls --mesh)"]
    for row in result["rows"]:
        lines.append(f"{row['shape']:6s} {row['delay']:5d} {row['n']:3d} "
                     f"{_figure(row['in_process'])} {_figure(row['distributed'], 11)} "
                     f"{_figure(row['mesh'])} "
                     f"{_figure(row['helics'])} {_ratio(row['distributed_over_helics']):>11s} "
                     f"{_ratio(row['in_process_over_distributed']):>11s} "
                     f"{_ratio(row['mesh_over_distributed']):>9s}")
    for name, reason in result["not_measured"].items():
        lines.append(f"{name}: not measured: {reason}")
    return "\n".join(lines)
