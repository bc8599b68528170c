"""Shared fixtures: experiment text builders and a CLI runner that never leaves processes behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

ARM_PD = """
name = "{name}"
dt = 0.001
steps = {steps}
seed = {seed}
mode = "{mode}"
step_deadline = {deadline}
startup_timeout = {startup}

[recording]
plot = false

[participants.plant]
kind = "mujoco"
model = "atdic_arm"
initial_q = [0.2, 0.5]
{plant_extra}

[participants.controller]
kind = "controller"
law = "{law}"
{controller_extra}

[participants.controller.trajectory]
type = "sinusoid"
offset = [0.2, 0.5]
amplitude = [0.3, 0.2]
frequency = [1.0, 0.7]
phase = [0.0, 0.5]

[links.state]
from = "plant.state"
to = "controller.state"
{state_extra}

[links.command]
from = "controller.command"
to = "plant.command"
initial = {{ mode = "torque", u = [0.0, 0.0] }}
{command_extra}
"""


def arm_experiment(tmp_path: Path, *, name: str = "arm", steps: int = 400, seed: int = 1,
                   mode: str = "lockstep", law: str = "pd", deadline: float = 5.0,
                   startup: float = 30.0, plant_extra: str = "", controller_extra: str = "",
                   state_extra: str = "", command_extra: str = "") -> Path:
    """Write the 2-DoF arm + controller experiment and return its path."""
    text = ARM_PD.format(name=name, steps=steps, seed=seed, mode=mode, law=law,
                         deadline=deadline, startup=startup, plant_extra=plant_extra,
                         controller_extra=controller_extra, state_extra=state_extra,
                         command_extra=command_extra)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


class Cli:
    """`cosim` as a child process of the test, killed by pid if a test fails midway."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, **kwargs) -> subprocess.Popen:
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *args], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env, start_new_session=True, **kwargs)
        self.procs.append(proc)
        return proc

    def run(self, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
        proc = self.start(*args)
        out, err = proc.communicate(timeout=timeout)
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)

    def cleanup(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=10)


@pytest.fixture
def cli():
    runner = Cli()
    yield runner
    runner.cleanup()


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie still answers kill(0); read its state
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def same_values(a, b) -> None:
    """Two loaded recordings hold the same channels, steps and values, bit for bit."""
    assert set(a) == set(b)
    for name in a:
        assert np.array_equal(a[name].k, b[name].k), name
        for field, column in a[name].fields.items():
            if isinstance(column, np.ndarray):
                assert column.tobytes() == b[name][field].tobytes(), (name, field)
            else:
                assert column == b[name][field], (name, field)
