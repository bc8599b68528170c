"""Failures end a run within a second, name the culprit, keep the recording, leave no process."""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
from conftest import arm_experiment, pid_alive

from orchestrator.recording import load_recording


class LineWatcher:
    """Reads a child's stderr on a thread, timestamping each line, and lets a test wait on one."""

    def __init__(self, stream) -> None:
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._cond:
                self.lines.append((time.time(), line.rstrip("\n")))
                self._cond.notify_all()
        with self._cond:
            self.lines.append((time.time(), "<eof>"))
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float = 60.0) -> tuple[float, re.Match]:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for stamp, line in self.lines[seen:]:
                    match = regex.search(line)
                    if match:
                        return stamp, match
                    if line == "<eof>":
                        raise AssertionError(f"{pattern!r} never printed:\n" + self.text())
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"{pattern!r} not printed in {timeout} s:\n"
                                         + self.text())
                self._cond.wait(left)

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines[-60:])


def pids_of(watcher: LineWatcher) -> dict[str, int]:
    out = {}
    for name in ("plant", "controller"):
        _, match = watcher.wait_for(rf"started {name} \(pid (\d+)\)")
        out[name] = int(match.group(1))
    return out


def finished(proc, timeout: float = 60.0) -> int:
    return proc.wait(timeout=timeout)


def test_killed_participant_aborts_the_run_within_a_second(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    watcher.wait_for(r"^step \d+/400000")  # progress: the run is stepping
    killed_at = time.time()
    os.kill(pids["controller"], signal.SIGKILL)
    aborted_at, _ = watcher.wait_for(r"run aborted: .*controller")
    assert finished(proc) == 1
    assert aborted_at - killed_at < 1.0, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "aborted"
    assert summary["failed_participant"] == "controller"
    assert "SIGKILL" in summary["reason"]
    last = summary["last_completed_step"]
    assert last > 0 and f"step {summary['participants']['controller']['last_completed_step']}" \
        in summary["reason"]
    recording = load_recording(out)
    assert recording["plant.state"].k.max() >= last
    assert np.all(np.diff(recording["plant.state"].k) == 1)
    for pid in pids.values():
        assert not pid_alive(pid)


def test_participant_that_stops_stepping_is_named_after_the_deadline(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=5000, deadline=0.5,
                          controller_extra='fault = { kind = "hang", at_step = 700 }')
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out), "-q")
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    assert finished(proc) == 1, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "controller", summary["reason"]
    assert "stopped stepping" in summary["reason"] and "step 700" in summary["reason"]
    assert summary["last_completed_step"] == 699
    log = (out / "logs" / "controller.log").read_text()
    hung_at = float(re.search(r"wall time ([0-9.]+)", log).group(1))
    # detection is the deadline plus at most a second of the orchestrator's own work
    assert summary["aborted_at"] - hung_at < 0.5 + 1.0
    recording = load_recording(out)
    assert recording["controller.command"].k.max() == 699
    for pid in pids.values():
        assert not pid_alive(pid)


def test_crash_in_participant_code_is_reported_with_its_error(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=2000,
                          controller_extra='fault = { kind = "crash", at_step = 321 }')
    out = tmp_path / "run"
    result = cli.run("run", str(path), "--out", str(out), "-q")
    assert result.returncode == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "controller"
    assert "InjectedCrash" in summary["reason"] and "step 321" in summary["reason"]
    assert summary["last_completed_step"] == 320
    assert "run aborted" in result.stderr


def test_hard_exit_is_reported_with_exit_code(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=2000,
                          plant_extra='fault = { kind = "exit", at_step = 100 }')
    out = tmp_path / "run"
    result = cli.run("run", str(path), "--out", str(out), "-q")
    assert result.returncode == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "plant"
    assert "exited with code 17" in summary["reason"]


def test_ctrl_c_ends_the_run_cleanly(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    watcher.wait_for(r"^step \d+/400000")
    os.kill(proc.pid, signal.SIGINT)
    assert finished(proc) == 130, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert load_recording(out)["plant.state"].k.max() >= summary["last_completed_step"]
    for pid in pids.values():
        assert not pid_alive(pid)


def test_non_finite_and_corrupt_commands_are_refused_and_counted(tmp_path, cli):
    path = arm_experiment(
        tmp_path, steps=300,
        controller_extra='fault = { kind = "nan", at_step = 50, port = "command" }')
    out = tmp_path / "nan"
    result = cli.run("run", str(path), "--out", str(out), "-q")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["participants"]["plant"]["refused_commands"] == 1
    status = load_recording(out)["plant.status"]
    assert status["values"][-1][0] == 1

    path = arm_experiment(
        tmp_path, name="corrupt", steps=300,
        controller_extra='fault = { kind = "corrupt", at_step = 60, port = "command" }')
    out = tmp_path / "corrupt"
    result = cli.run("run", str(path), "--out", str(out), "-q")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["participants"]["plant"]["refused_commands"] == 1
    assert summary["participants"]["plant"]["input.command.rejected"] == 1


def test_bad_experiment_file_is_a_clear_error_before_anything_starts(tmp_path, cli):
    bad = tmp_path / "bad.toml"
    bad.write_text('dt = "fast"\n[participants.plant]\nkind = "mujoco"\nmodel = "nope.xml"\n')
    result = cli.run("run", str(bad))
    assert result.returncode == 2
    assert "dt: expected a number" in result.stderr
    assert "participants.plant.model" in result.stderr
    assert "duration" in result.stderr


def test_participant_that_never_shows_up_is_named(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=200, startup=3.0)
    out = tmp_path / "run"
    orch = cli.start("run", str(path), "--external", "--out", str(out), "-q")
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"listening on (tcp/[0-9.]+:\d+)")
    plant = cli.start("serve", "plant", "--experiment", str(path), "--connect", match.group(1))
    assert finished(orch) == 1, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert "controller" in summary["reason"] and "never announced" in summary["reason"]
    plant.wait(timeout=20)
    assert not pid_alive(plant.pid)


def test_external_participants_run_exactly_as_launched_ones(tmp_path, cli):
    from orchestrator.config import load_experiment
    from orchestrator.run import execute

    path = arm_experiment(tmp_path, steps=300, command_extra="delay = 2")
    out = tmp_path / "ext"
    orch = cli.start("run", str(path), "--external", "--out", str(out), "-q",
                     "--set", "seed=9")
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"listening on (tcp/[0-9.]+:\d+)")
    served = [cli.start("serve", name, "--experiment", str(path), "--connect", match.group(1))
              for name in ("controller", "plant")]
    assert finished(orch) == 0, watcher.text()
    for proc in served:
        assert proc.wait(timeout=20) == 0
    code, folder, _ = execute(load_experiment(path, seed=9), tmp_path / "local",
                              in_process=True, quiet=True)
    assert code == 0
    a, b = load_recording(out), load_recording(folder.path)
    assert a["plant.state"]["q"].tobytes() == b["plant.state"]["q"].tobytes()


def test_run_folder_has_everything_a_user_needs(tmp_path, cli):
    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "qs"
    result = cli.run("run", str(root / "experiments" / "quickstart.toml"), "--out", str(out),
                     "--set", "duration=0.5", "-q")
    assert result.returncode == 0, result.stderr[-3000:]
    for name in ("experiment.resolved.toml", "recording.mcap", "summary.json", "tracking.png"):
        assert (out / name).exists(), name
    resolved = (out / "experiment.resolved.toml").read_text()
    assert "git_commit" in resolved and "mujoco" in resolved
    inspect = cli.run("inspect", str(out))
    assert inspect.returncode == 0 and "end-effector RMSE" in inspect.stdout


def test_participants_leave_when_the_orchestrator_is_killed(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    proc = cli.start("run", str(path), "--out", str(tmp_path / "run"))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    watcher.wait_for(r"^step \d+/400000")
    os.killpg(proc.pid, signal.SIGKILL)  # the orchestrator only: participants have own sessions
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while any(pid_alive(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.02)  # orphans are not our children: nothing to wait on but their pids
    alive = [name for name, pid in pids.items() if pid_alive(pid)]
    for pid in pids.values():
        if pid_alive(pid):
            os.kill(pid, signal.SIGKILL)
    assert not alive, f"still running after the orchestrator died: {alive}"


def test_realtime_run_that_falls_behind_fails_when_told_to(tmp_path, cli):
    # 1000x real time with 1 ms steps asks for a million steps per second: it must fall behind
    path = arm_experiment(tmp_path, steps=20_000, mode="realtime")
    out = tmp_path / "rt"
    result = cli.run("run", str(path), "--out", str(out), "-q", "--set", "realtime_factor=1000",
                     "--set", "max_lag=0.02")
    assert result.returncode == 1, result.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert "fell behind real time" in summary["reason"]
    assert summary["realtime"]["overruns"] > 0


def test_in_process_hang_is_caught_by_the_watchdog(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=5000, deadline=0.5,
                          controller_extra='fault = { kind = "hang", at_step = 300 }')
    out = tmp_path / "run"
    result = cli.run("run", str(path), "--in-process", "--out", str(out), "-q")
    assert result.returncode == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "controller"
    assert summary["last_completed_step"] == 299
    assert load_recording(out)["plant.state"].k.max() == 299


def test_in_process_crash_keeps_the_recording(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=2000,
                          plant_extra='fault = { kind = "crash", at_step = 250 }')
    out = tmp_path / "run"
    result = cli.run("run", str(path), "--in-process", "--out", str(out), "-q")
    assert result.returncode == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "plant" and "InjectedCrash" in summary["reason"]
    assert summary["last_completed_step"] == 249
    assert load_recording(out)["controller.command"].k.max() == 249


def test_garbage_on_the_bus_is_counted_and_never_reaches_the_law(tmp_path, cli):
    import msgpack

    import messages
    from services.runtime import bus

    path = arm_experiment(tmp_path, steps=2500, mode="realtime")
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    _, match = watcher.wait_for(r"run (\S+): orchestrator on (tcp/\S+)")
    run_id, endpoint = match.group(1), match.group(2)
    watcher.wait_for(r"controller is ready")
    watcher.wait_for(r"plant is ready")
    keys = bus.Keys(run_id)
    session = bus.open_session([], [endpoint])
    try:
        key = keys.data("plant", "controller", "command")
        publisher = bus.declare_reliable_publisher(session, key)
        matched = threading.Event()
        listener = publisher.declare_matching_listener(
            lambda status: matched.set() if status.matching else None)
        if publisher.matching_status.matching:
            matched.set()
        assert matched.wait(10), "the plant's inbox never became visible to the test session"
        publisher.put(b"\xc1 definitely not msgpack")
        publisher.put(msgpack.packb({"v": 99, "t": "JointCommand"}))
        foreign = messages.encode(messages.JointCommand("torque", messages.array([1e9, 1e9])),
                                  run="some-other-run", src="controller", port="command", k=5)
        publisher.put(foreign)
        # an Abort that does not come from this run's orchestrator must not stop the run
        publisher.put(messages.encode(messages.Abort("spoof", "x", 1), run="some-other-run",
                                      src="orchestrator"))
        listener.undeclare()
    finally:
        session.close()
    assert finished(proc, timeout=60) == 0, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    plant = summary["participants"]["plant"]
    assert plant["undecodable"] == 2
    assert plant["foreign"] == 2
    assert plant["refused_commands"] == 0


def test_killed_external_participant_is_seen_through_its_liveliness(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    out = tmp_path / "ext"
    orch = cli.start("run", str(path), "--external", "--out", str(out))
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"listening on (tcp/[0-9.]+:\d+)")
    served = {name: cli.start("serve", name, "--experiment", str(path), "--connect",
                              match.group(1)) for name in ("plant", "controller")}
    watcher.wait_for(r"^step \d+/400000")
    killed_at = time.time()
    os.kill(served["controller"].pid, signal.SIGKILL)
    aborted_at, _ = watcher.wait_for(r"run aborted: .*controller.*vanished")
    assert aborted_at - killed_at < 1.0, watcher.text()
    assert finished(orch) == 1
    assert served["plant"].wait(timeout=20) != 0  # told to stop, it stops


def test_recording_survives_the_orchestrator_being_killed(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    _, match = watcher.wait_for(r"^step (\d+)/400000")
    reached = int(match.group(1))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while any(pid_alive(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.02)  # orphans are not our children: nothing to wait on but their pids
    assert not (out / "recording.mcap").exists()
    assert (out / "recording.spill").exists()
    recording = load_recording(out)  # rebuilt from the spill
    assert (out / "recording.mcap").exists()
    k = recording["plant.state"].k
    # progress is printed from reports whose records reached the spill before the print
    assert k.max() >= reached - 1 and np.all(np.diff(k) == 1)


def test_bad_endpoints_are_clear_errors(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=100)
    result = cli.run("run", str(path), "--listen", "tcp/nonsense", "--out",
                     str(tmp_path / "run"), "-q")
    assert result.returncode == 1
    assert "cannot open a Zenoh session listening on ['tcp/nonsense']" in result.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "aborted" and "tcp/nonsense" in summary["reason"]
    served = cli.run("serve", "plant", "--experiment", str(path), "--connect", "bogus://x",
                     "--timeout", "2")
    assert served.returncode == 2 and "bogus://x" in served.stderr
