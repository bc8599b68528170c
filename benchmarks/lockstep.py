"""`cosim bench lockstep`: our lock-step core against raw Zenoh and HELICS, side by side.

All figures come from one invocation on one machine, so the ratios are what matter; the
absolute numbers move with the machine's load. Steps per second are measured over the
stepping phase only (start-up, process launch and writing the run folder excluded).
"""

from __future__ import annotations

import logging
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import baselines
from cosim import messages
from cosim.orchestrator.config import load_experiment_text
from cosim.orchestrator.run import execute

log = logging.getLogger("cosim.bench")

HELICS_INSTALL = "install the bench extra in the checkout: pip install -e '.[bench]'"

BENCH_EXPERIMENT = """
name = "bench-lockstep"
dt = 0.001
steps = {steps}
seed = 7
mode = "{mode}"

[recording]
plot = false

[participants.plant]
kind = "mujoco"
model = "atdic_arm"
initial_q = [0.2, 0.5]

[participants.controller]
kind = "controller"
law = "pd"
kp = [300.0, 300.0]
kd = [30.0, 30.0]

[participants.controller.trajectory]
type = "sinusoid"
offset = [0.2, 0.5]
amplitude = [0.3, 0.3]
frequency = [0.5, 0.5]
phase = [0.0, 0.0]

[links.state]
from = "plant.state"
to = "controller.state"

[links.command]
from = "controller.command"
to = "plant.command"
delay = {delay}
initial = {{ mode = "torque", u = [0.0, 0.0] }}
"""


def _experiment(steps: int, mode: str = "lockstep", delay: int = 0, base: Path | None = None):
    text = BENCH_EXPERIMENT.format(steps=steps, mode=mode, delay=delay)
    base = base or Path(tempfile.gettempdir())
    path = base / f"bench-{mode}-d{delay}.toml"
    path.write_text(text)
    return load_experiment_text(text, base_dir=base, source=str(path))


def _run(exp, out: Path, *, in_process: bool, secure: bool = True,
         mesh_tls: Path | None = None) -> float:
    # A fresh folder per round: a run never writes into a folder holding an earlier run.
    out = Path(tempfile.mkdtemp(prefix=f"{out.name}-", dir=out.parent))
    code, _folder, summary = execute(exp, out, in_process=in_process, quiet=True,
                                     secure=secure, tls=mesh_tls, mesh=mesh_tls is not None)
    if code != 0:
        raise RuntimeError(f"benchmark run failed: {summary['reason']}")
    return float(summary["steps_per_second"])


def make_test_certificates(folder: Path, names: list[str]) -> str | None:
    """A test CA and a certificate for each of ``names`` in ``folder`` (for the mesh rows);
    None, or why they could not be made."""
    script = Path(__file__).resolve().parents[1] / "docker" / "make-test-ca.sh"
    if not script.is_file():
        return f"{script} is not there (run the bench from a checkout)"
    try:
        made = subprocess.run(["bash", str(script), str(folder), *names],
                              capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"{script} failed: {err}"
    return None if made.returncode == 0 else f"{script} failed: {made.stderr.strip()}"


def joint_state_payload() -> bytes:
    """The bytes of one plant state message, so references carry the same payload."""
    state = messages.JointState(q=np.array([0.1, 0.2]), dq=np.array([0.3, 0.4]),
                                tau=np.array([1.0, 2.0]), ee_pos=np.array([0.5, 0.0, 0.6]))
    return messages.encode(state, run="bench-lockstep-20260101-000000-abcdef", src="plant",
                           port="state", k=123456)


def bench_lockstep(steps: int = 5000, quick: bool = False, rounds: int = 3) -> dict[str, Any]:
    """Steps per second of each configuration and the ratios between them.

    Each configuration runs ``rounds`` times, interleaved with the others so a burst of load
    from a neighbour hits all of them alike; the best round of each is reported (the least
    disturbed measurement of what the code can do), and every round is in ``rounds``.
    """
    if quick:
        steps, rounds = min(steps, 1500), 1
    payload = joint_state_payload()
    samples: dict[str, list[float]] = {}
    not_measured: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        base = Path(tmp)
        tls = base / "tls"
        why = make_test_certificates(tls, ["plant", "controller"])
        if why is not None:
            for name in ("distributed_mesh", "distributed_mesh_delay1", "zenoh_roundtrip_tls"):
                not_measured[name] = why
            log.warning("mesh rows not measured: %s", why)
        in_process_steps = max(steps * 10, 20000)
        configs = {
            "in_process": (lambda: _run(_experiment(in_process_steps, base=base),
                                        base / "inproc", in_process=True)),
            "distributed": (lambda: _run(_experiment(steps, base=base), base / "dist",
                                         in_process=False)),
            # the cost of security: the same run with --insecure (no credentials, no access
            # rules, participants linked peer to peer instead of through the orchestrator)
            "distributed_insecure": (lambda: _run(_experiment(steps, base=base),
                                                  base / "dist-open", in_process=False,
                                                  secure=False)),
            "distributed_delay1": (lambda: _run(_experiment(steps, delay=1, base=base),
                                                base / "dist-d1", in_process=False)),
            # the secured mesh: TLS links straight between the participants (--mesh)
            "distributed_mesh": (lambda: _run(_experiment(steps, base=base), base / "mesh",
                                              in_process=False, mesh_tls=tls)),
            "distributed_mesh_delay1": (lambda: _run(_experiment(steps, delay=1, base=base),
                                                     base / "mesh-d1", in_process=False,
                                                     mesh_tls=tls)),
            "strict": (lambda: _run(_experiment(steps, mode="strict", base=base),
                                    base / "strict", in_process=False)),
            "zenoh_roundtrip": lambda: baselines.zenoh_roundtrip(steps, payload),
            # the same over mutual TLS: what a mesh's links cost before any cosim code
            "zenoh_roundtrip_tls": lambda: baselines.zenoh_roundtrip(steps, payload, tls=tls),
            "helics": lambda: baselines.helics_exchange(steps, payload),
        }
        for _ in range(rounds):
            for name, measure in configs.items():
                if name in not_measured:
                    continue
                try:
                    rate = measure()
                except ImportError as err:
                    if name != "helics":
                        raise
                    not_measured[name] = f"helics is not installed ({err}); {HELICS_INSTALL}"
                    log.warning("HELICS row not measured: %s", not_measured[name])
                    continue
                samples.setdefault(name, []).append(rate)
    result: dict[str, Any] = {"steps": steps, "payload_bytes": len(payload)}
    for name in configs:
        values = samples.get(name)
        result[name] = max(values) if values else None
    result["not_measured"] = not_measured
    result["rounds"] = samples
    ratios = {
        "distributed_over_zenoh_roundtrip": result["distributed"] / result["zenoh_roundtrip"],
        "delay1_over_delay0": result["distributed_delay1"] / result["distributed"],
        "in_process_over_distributed": result["in_process"] / result["distributed"],
        "strict_over_distributed": result["strict"] / result["distributed"],
        "secure_over_insecure": result["distributed"] / result["distributed_insecure"],
    }
    if result["distributed_mesh"] is not None:
        ratios["mesh_over_zenoh_roundtrip"] = (result["distributed_mesh"]
                                               / result["zenoh_roundtrip"])
        ratios["mesh_over_star"] = result["distributed_mesh"] / result["distributed"]
        ratios["mesh_delay1_over_zenoh_roundtrip"] = (result["distributed_mesh_delay1"]
                                                      / result["zenoh_roundtrip"])
        ratios["mesh_over_zenoh_roundtrip_tls"] = (result["distributed_mesh"]
                                                   / result["zenoh_roundtrip_tls"])
    if result["helics"] is not None:
        ratios["distributed_over_helics"] = result["distributed"] / result["helics"]
    result["ratios"] = ratios
    result["targets"] = {
        "distributed_over_zenoh_roundtrip": ">= 0.8",
        "mesh_over_zenoh_roundtrip": ">= 0.8",
        "mesh_delay1_over_zenoh_roundtrip": "> 1",
        "in_process": ">= 50000 steps/s",
        "delay1_over_delay0": "> 1",
    }
    return result


ROWS = {
    "in_process": "in-process",
    "distributed": "distributed (lock-step, d=0)",
    "distributed_insecure": "distributed, --insecure (d=0)",
    "distributed_delay1": "distributed (lock-step, d=1)",
    "distributed_mesh": "distributed, --tls --mesh (d=0)",
    "distributed_mesh_delay1": "distributed, --tls --mesh (d=1)",
    "strict": "distributed (strict barrier)",
    "zenoh_roundtrip": "raw zenoh round trip",
    "zenoh_roundtrip_tls": "raw zenoh round trip, mutual TLS",
    "helics": "HELICS (broker + 2 federates)",
}


def format_table(result: dict[str, Any]) -> str:
    """The figures of ``bench_lockstep`` as an aligned text table, one row per configuration."""
    lines = [f"lock-step benchmark, 2-DoF arm + PD, {result['steps']} steps, "
             f"payload {result['payload_bytes']} B"]
    for key, label in ROWS.items():
        value = result[key]
        shown = (f"not measured: {result['not_measured'][key]}" if value is None
                 else f"{value:12,.0f} steps/s")
        lines.append(f"  {label:32s} {shown}")
    lines.append("ratios:")
    for key, value in result["ratios"].items():
        lines.append(f"  {key:36s} {value:6.2f}")
    return "\n".join(lines)
