"""The compose deployment on a real Docker engine: same values as in-process, netem, a kill."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from cosim.messages.recording import load_recording
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute
from tests.helpers import ROOT, same_values

pytestmark = [pytest.mark.compose, pytest.mark.timeout(1800)]

IMAGE = "cosim:compose-test"
# One lock-step message per step crosses the delayed interface: keep the netem run short.
NETEM_DELAY_MS = 20
NETEM_STEPS_S = "0.2"
# Where the kernel has no netem: 256 kbit/s makes the few-kB admin-space reply of each
# probe take tens of ms to leave the controller.
TBF = "tbf rate 256kbit burst 1600 latency 500ms"
TBF_MIN_EXTRA_MS = 5.0


def _run(cmd: list[str], timeout: float, env: dict[str, str] | None = None,
         check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout[-4000:]}"
                             f"\n{proc.stderr[-4000:]}")
    return proc


def _engine() -> str:
    """Why the engine cannot be used, or '' when it answers."""
    if shutil.which("docker") is None:
        return "no docker client on PATH"
    try:
        proc = subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"],
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"docker info failed: {err}"
    if proc.returncode != 0:
        return f"the Docker engine does not answer: {proc.stderr.strip()[:300]}"
    return ""


def _compose_command() -> list[str]:
    for cmd in (["docker", "compose"], ["docker-compose"]):
        try:
            if subprocess.run(cmd + ["version"], capture_output=True, timeout=30).returncode == 0:
                return cmd
        except (OSError, subprocess.TimeoutExpired):
            continue
    pytest.fail("the Docker engine answers but neither `docker compose` nor `docker-compose` "
                "runs")


@pytest.fixture(scope="module")
def image() -> str:
    """The project image on a locally built base and local wheels; Docker's cache keeps
    repeated builds to seconds, the base image is cached by content hash."""
    reason = _engine()
    if reason:
        print(f"SKIPPED compose tests: {reason}", file=sys.stderr)
        pytest.skip(reason)
    t0 = time.monotonic()
    base = _run(["bash", "docker/make-base-image.sh"], timeout=1800).stdout.strip().splitlines()[-1]
    env = {**os.environ, "PYTHON": sys.executable}
    _run(["bash", "docker/make-wheels.sh"], timeout=1200, env=env)
    old = _run(["docker", "images", "-q", IMAGE], timeout=60).stdout.strip()
    _run(["docker", "build", "--network", "none", "--build-arg", f"BASE_IMAGE={base}",
          "-t", IMAGE, "."], timeout=1800)
    new = _run(["docker", "images", "-q", IMAGE], timeout=60).stdout.strip()
    if old and old != new:
        # The superseded build would pile up on disk run after run.
        _run(["docker", "rmi", old], timeout=120, check=False)
    print(f"image {IMAGE} on {base} ready in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return IMAGE


def in_process_in_image(image: str, runs: Path, *sets: str,
                        experiment: str = "experiments/quickstart.toml") -> Path:
    """The experiment run in one process inside the image: what a compose run's values must
    equal bit for bit. Not this host's interpreter: the same code gives other last bits with
    another build (the quickstart's IK did, between this host's Python 3.11.7 and the
    image's Debian 3.11.2, with the same numpy, pinocchio and MuJoCo wheels)."""
    _run(["docker", "run", "--rm", "--network", "none",
          "-v", f"{ROOT / 'experiments'}:/opt/cosim/experiments:ro",
          "-v", f"{runs}:/opt/cosim/runs", image, "run", experiment, "--in-process",
          "--out", "runs/local", "-q", *(arg for kv in sets for arg in ("--set", kv))],
         timeout=600)
    return runs / "local"


class Compose:
    """One compose project with its own name, run folder and a guaranteed `down`."""

    def __init__(self, image: str, runs: Path, files: tuple[str, ...] = ("compose.yaml",),
                 **variables: str) -> None:
        self.cmd = _compose_command()
        self.project = f"cosimtest{uuid.uuid4().hex[:8]}"
        self.runs = runs
        runs.mkdir(parents=True, exist_ok=True)
        self.files = [arg for f in files for arg in ("-f", f)]
        self.env = {**os.environ, "COSIM_IMAGE": image, "RUNS_DIR": str(runs),
                    "EXPERIMENTS_DIR": str(ROOT / "experiments"), **variables}

    def __call__(self, *args: str, timeout: float = 600, check: bool = True
                 ) -> subprocess.CompletedProcess:
        return _run(self.cmd + ["-p", self.project, *self.files, *args], timeout=timeout,
                    env=self.env, check=check)

    def container(self, service: str) -> str:
        return self("ps", "-q", service).stdout.strip()

    def down(self) -> None:
        self("down", "--volumes", "--remove-orphans", "--timeout", "5", timeout=300, check=False)

    def summary(self, name: str = "compose") -> dict:
        return json.loads((self.runs / name / "summary.json").read_text())


def test_compose_with_mutual_tls_between_the_containers(image, tmp_path):
    runs = tmp_path / "runs"
    made = subprocess.run(["bash", str(ROOT / "docker" / "make-test-ca.sh"), str(runs / "tls"),
                           "plant", "controller"], capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    # the run folder is mounted in every container: the test CA travels with it
    compose = Compose(image, runs, COSIM_RUN_ARGS="--tls runs/tls",
                      COSIM_SERVE_ARGS="--tls runs/tls")
    try:
        proc = compose("up", "--abort-on-container-exit", "--exit-code-from", "orchestrator",
                       timeout=600, check=False)
    finally:
        compose.down()
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    assert "orchestrator listening on tls/0.0.0.0:7447" in proc.stdout + proc.stderr
    assert compose.summary()["status"] == "completed"
    assert not (runs / "compose" / "access").exists()
    same_values(load_recording(runs / "compose"), load_recording(in_process_in_image(image, runs)))


def test_compose_quickstart_records_what_in_process_records(image, tmp_path):
    compose = Compose(image, tmp_path / "runs")
    try:
        t0 = time.monotonic()
        proc = compose("up", "--abort-on-container-exit", "--exit-code-from", "orchestrator",
                       timeout=600, check=False)
        wall = time.monotonic() - t0
    finally:
        compose.down()
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    summary = compose.summary()
    assert summary["status"] == "completed"
    assert summary["execution"] == "external"
    hosts = {info["host"] for info in summary["participants"].values()}
    assert len(hosts) == 2, hosts  # two containers, two host names
    local = in_process_in_image(image, compose.runs)
    same_values(load_recording(compose.runs / "compose"), load_recording(local))
    local_summary = json.loads((local / "summary.json").read_text())
    print(f"compose up: {wall:.1f} s wall, {summary['steps_per_second']:,.0f} steps/s "
          f"(in-process {local_summary['steps_per_second']:,.0f} steps/s)", file=sys.stderr)


def test_compose_runs_one_container_per_placement_group(image, tmp_path):
    """motor_arm2 with the plant and its motor FMU in one [placement] group: the plant
    container serves the group, the controller its own; the values are the in-process ones."""
    placement = 'placement.arm=["plant","motor"]'
    compose = Compose(image, tmp_path / "runs", EXPERIMENT="experiments/motor_arm2.toml",
                      PLANT="arm", COSIM_RUN_ARGS=f"--set {placement} --set duration=1.0")
    try:
        proc = compose("up", "--abort-on-container-exit", "--exit-code-from", "orchestrator",
                       timeout=600, check=False)
    finally:
        compose.down()
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    summary = compose.summary()
    assert summary["status"] == "completed", summary["reason"]
    hosts = {name: info["host"] for name, info in summary["participants"].items()}
    assert hosts["plant"] == hosts["motor"] != hosts["controller"], hosts
    exp = load_experiment(ROOT / "experiments" / "motor_arm2.toml",
                          overrides=[placement, "duration=1.0"])
    code, local, local_summary = execute(exp, tmp_path / "local", in_process=True, quiet=True)
    assert code == 0, local_summary["reason"]
    same_values(load_recording(compose.runs / "compose"), load_recording(local.path))


def _qdisc_works(image: str, qdisc: str) -> bool:
    """Whether the host kernel has this qdisc (sch_netem is a module some kernels lack)."""
    proc = _run(["docker", "run", "--rm", "--network", "none", "--cap-add", "NET_ADMIN",
                 "--entrypoint", "sh", image, "-c", f"tc qdisc add dev lo root {qdisc}"],
                timeout=120, check=False)
    return proc.returncode == 0


def test_tc_latency_shows_in_the_measured_round_trip(image, tmp_path):
    netem = f"netem delay {NETEM_DELAY_MS}ms"
    if _qdisc_works(image, netem):
        qdisc = netem
    else:
        # This kernel has no sch_netem: a rate limit delays the controller's packets too.
        print("the kernel has no sch_netem: shaping with tbf instead", file=sys.stderr)
        qdisc = TBF
    compose = Compose(image, tmp_path / "runs", ("compose.yaml", "compose.netem.yaml"),
                      TC_QDISC=qdisc, COSIM_NET_PROBE_PERIOD="0.05",
                      COSIM_RUN_ARGS=f"--set duration={NETEM_STEPS_S} --set recording.plot=false")
    try:
        proc = compose("up", "--abort-on-container-exit", "--exit-code-from", "orchestrator",
                       timeout=600, check=False)
    finally:
        compose.down()
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    summary = compose.summary()
    controller, plant = summary["participants"]["controller"], summary["participants"]["plant"]
    assert controller["net_rtt_samples"] >= 3 and plant["net_rtt_samples"] >= 3
    print(f"{qdisc} on the controller: round trip controller "
          f"{controller['net_rtt_median_ms']:.2f} ms (min {controller['net_rtt_min_ms']:.2f}), "
          f"plant {plant['net_rtt_median_ms']:.2f} ms (min {plant['net_rtt_min_ms']:.2f}); "
          f"{summary['steps_per_second']:,.0f} steps/s", file=sys.stderr)
    if qdisc == netem:
        # Egress delay on the controller: each round trip to it crosses the delay once.
        assert controller["net_rtt_min_ms"] >= NETEM_DELAY_MS
        assert (controller["net_rtt_median_ms"] - plant["net_rtt_median_ms"]
                >= 0.75 * NETEM_DELAY_MS)
    else:
        # A probe that finds the token bucket full passes at once, so the minimum can be as
        # fast as the plant's: the shaping shows in the median.
        assert (controller["net_rtt_median_ms"]
                >= plant["net_rtt_median_ms"] + TBF_MIN_EXTRA_MS)
    # Lock-step: the network changes the step rate, never the values.
    local = in_process_in_image(image, compose.runs, f"duration={NETEM_STEPS_S}",
                                "recording.plot=false")
    same_values(load_recording(compose.runs / "compose"), load_recording(local))


def test_killed_controller_container_aborts_the_run(image, tmp_path):
    # Real time, so that the run is still stepping when the controller is killed.
    compose = Compose(image, tmp_path / "runs",
                      COSIM_RUN_ARGS="--set mode=realtime --set duration=60 "
                      "--set recording.plot=false")
    try:
        compose("up", "--detach", timeout=300)
        orchestrator = compose.container("orchestrator")
        deadline = time.monotonic() + 120
        while "step " not in compose("logs", "orchestrator").stdout:
            assert time.monotonic() < deadline, compose("logs").stdout[-6000:]
            time.sleep(0.5)
        _run(["docker", "kill", compose.container("controller")], timeout=60)
        code = int(_run(["docker", "wait", orchestrator], timeout=120).stdout.strip())
        logs = compose("logs", "orchestrator").stdout
    finally:
        compose.down()
    assert code == 1, logs[-4000:]
    assert "run aborted: participant 'controller'" in logs, logs[-4000:]
    summary = compose.summary()
    assert summary["status"] == "aborted"
    assert summary["failed_participant"] == "controller"
