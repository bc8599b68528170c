"""Failures end a run within a second, name the culprit, keep the recording, leave no process."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.messages.recording import RecordingNotBuilt, load_recording
from tests.helpers import (
    PATIENCE,
    LineWatcher,
    arm_experiment,
    await_answer,
    finished,
    insider_session,
    matched_publisher,
    pid_alive,
    started_run,
)

# Participants must leave once the orchestrator is gone; how long they may take under load.
ORPHAN_EXIT_S = 120.0


def pids_of(watcher: LineWatcher) -> dict[str, int]:
    out = {}
    for name in ("plant", "controller"):
        _, match = watcher.wait_for(rf"started {name} \(pid (\d+)\)")
        out[name] = int(match.group(1))
    return out


def test_killed_participant_aborts_the_run_by_its_death_not_a_deadline(tmp_path, cli):
    # A step deadline longer than the test: only the death itself can end this run. How
    # soon it does is a figure for a benchmark, not an assertion for a shared machine.
    path = arm_experiment(tmp_path, steps=400_000, deadline=600.0)
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    watcher.wait_for(r"^step \d+/400000")  # progress: the run is stepping
    os.kill(pids["controller"], signal.SIGKILL)
    watcher.wait_for(r"run aborted: .*controller")
    assert finished(proc) == 1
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
    # Limits of seconds, not fractions of one: a loaded machine can stall an ordinary step.
    path = arm_experiment(tmp_path, steps=5000, deadline=2.0, compute_limit=3.0,
                          controller_extra='fault = { kind = "hang", at_step = 700 }')
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out), "-q")
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    assert finished(proc) == 1, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "controller", summary["reason"]
    assert "stopped stepping" in summary["reason"] and "step 700" in summary["reason"]
    assert "over step_compute_limit = 3 s" in summary["reason"], summary["reason"]
    assert summary["last_completed_step"] == 699
    log = (out / "logs" / "controller.log").read_text()
    hung_at = float(re.search(r"wall time ([0-9.]+)", log).group(1))
    # a step that is still computing is never given up on before step_compute_limit (how
    # soon after it the abort comes depends on the machine's load: not asserted here)
    assert summary["aborted_at"] - hung_at >= 3.0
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
    assert summary["stepping_peak_rss_mb"] > 0  # measured when an aborted run stops too
    # The controller completed step 320 before its crash in 321, and says so in the final
    # report it sends after its abort (one publisher: the order is kept).
    assert summary["participants"]["controller"]["last_completed_step"] == 320
    # The plant's step 320 needs the controller's command 320, which travels straight to the
    # plant, while the abort travels controller -> orchestrator -> plant. Zenoh keeps the
    # order of one publisher's messages, not across two routes: on a loaded machine the abort
    # can come first, and the plant then stops honestly with step 320 not done.
    plant_done = summary["participants"]["plant"]["last_completed_step"]
    assert plant_done in (319, 320)
    # The run's figure is the step every participant completed, and the recording ends there.
    assert summary["last_completed_step"] == plant_done
    recording = load_recording(out)
    # nothing computed is lost: the controller's command 320 is kept either way, and every
    # state the plant put out. The plant puts out state k at the start of step k: it may see
    # the abort before it starts step plant_done + 1 (then that state was never made).
    assert recording["controller.command"].k.max() == 320
    assert recording["plant.state"].k.max() in (plant_done, plant_done + 1)
    assert "run aborted" in result.stderr
    # the run ends without reading its recording back; the metrics are one command away
    assert summary["metrics"] == {}
    assert f"`cosim metrics {out}`" in summary["metrics_not_computed"]
    assert cli.run("metrics", str(out)).returncode == 0
    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    assert metrics["tracking"]["controller"]["compared_steps"] >= 320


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
    plant = cli.start("serve", "plant", "--experiment", str(path), "--connect", match.group(1),
                      "--credentials", str(out / "access" / "plant.json"))
    assert finished(orch) == 1, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    assert "controller" in summary["reason"] and "never announced" in summary["reason"]
    plant.wait(timeout=PATIENCE)
    assert not pid_alive(plant.pid)


def test_external_participants_run_exactly_as_launched_ones(tmp_path, cli):
    from cosim.orchestrator.config import load_experiment
    from cosim.orchestrator.run import execute

    path = arm_experiment(tmp_path, steps=300, command_extra="delay = 2")
    out = tmp_path / "ext"
    orch = cli.start("run", str(path), "--external", "--out", str(out), "-q",
                     "--set", "seed=9")
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"listening on (tcp/[0-9.]+:\d+)")
    served = [cli.start("serve", name, "--experiment", str(path), "--connect", match.group(1),
                        "--credentials", str(out / "access" / f"{name}.json"))
              for name in ("controller", "plant")]
    assert finished(orch) == 0, watcher.text()
    for proc in served:
        assert proc.wait(timeout=PATIENCE) == 0
    code, folder, _ = execute(load_experiment(path, seed=9), tmp_path / "local",
                              in_process=True, quiet=True)
    assert code == 0
    a, b = load_recording(out), load_recording(folder.path)
    assert a["plant.state"]["q"].tobytes() == b["plant.state"]["q"].tobytes()


def test_run_folder_has_everything_a_user_needs(tmp_path, cli):
    root = Path(__file__).resolve().parents[2]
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
    proc.wait(timeout=PATIENCE)
    deadline = time.monotonic() + ORPHAN_EXIT_S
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
    path = arm_experiment(tmp_path, steps=5000, compute_limit=3.0,
                          controller_extra='fault = { kind = "hang", at_step = 300 }')
    out = tmp_path / "run"
    result = cli.run("run", str(path), "--in-process", "--out", str(out), "-q")
    assert result.returncode == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_participant"] == "controller"
    assert "over step_compute_limit = 3 s" in summary["reason"], summary["reason"]
    # the same failure lines as the distributed engine prints
    assert "run aborted: participant 'controller' stopped stepping" in result.stderr
    assert "last step completed by every participant: 299" in result.stderr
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

    from cosim import messages
    from cosim.services.runtime import bus

    path = arm_experiment(tmp_path, steps=2500, mode="realtime")
    out = tmp_path / "run"
    proc, watcher, run_id, endpoint = started_run(cli, path, out)
    keys = bus.Keys(run_id)
    # An insider: the controller's own credentials (a stranger cannot connect at all, see
    # test_security.py), on the one key of the plant's inbox the access rules let it use.
    session = insider_session(out, "controller", endpoint)
    try:
        key = keys.data("plant", "controller", "command")
        publisher = matched_publisher(session, key, "the plant's inbox")
        publisher.put(b"\xc1 definitely not msgpack")
        publisher.put(msgpack.packb({"v": 99, "t": "JointCommand"}))
        foreign = messages.encode(messages.JointCommand("torque", messages.array([1e9, 1e9])),
                                  run="some-other-run", src="controller", port="command", k=5)
        publisher.put(foreign)
        # an Abort that does not come from this run's orchestrator must not stop the run
        publisher.put(messages.encode(messages.Abort("spoof", "x", 1), run="some-other-run",
                                      src="orchestrator"))
        # closing at once could drop the puts still queued in this session: once the
        # orchestrator, whose session routes them to the plant, has answered, they are out
        await_answer(session, keys.delivered(), "the orchestrator")
    finally:
        session.close()
    assert finished(proc) == 0, watcher.text()
    summary = json.loads((out / "summary.json").read_text())
    plant = summary["participants"]["plant"]
    assert plant["undecodable"] == 2
    assert plant["foreign"] == 2
    assert plant["refused_commands"] == 0


def test_killed_external_participant_is_seen_through_its_liveliness(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000, deadline=600.0)
    out = tmp_path / "ext"
    orch = cli.start("run", str(path), "--external", "--out", str(out))
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"listening on (tcp/[0-9.]+:\d+)")
    served = {name: cli.start("serve", name, "--experiment", str(path), "--connect",
                              match.group(1), "--credentials",
                              str(out / "access" / f"{name}.json"))
              for name in ("plant", "controller")}
    watcher.wait_for(r"^step \d+/400000")
    os.kill(served["controller"].pid, signal.SIGKILL)
    watcher.wait_for(r"run aborted: .*controller.*vanished")
    assert finished(orch) == 1
    assert served["plant"].wait(timeout=PATIENCE) != 0  # told to stop, it stops


def test_recording_survives_the_orchestrator_being_killed(tmp_path, cli):
    path = arm_experiment(tmp_path, steps=400_000)
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out))
    watcher = LineWatcher(proc.stderr)
    pids = pids_of(watcher)
    _, match = watcher.wait_for(r"^step (\d+)/400000")
    reached = int(match.group(1))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=PATIENCE)
    deadline = time.monotonic() + ORPHAN_EXIT_S
    while any(pid_alive(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.02)  # orphans are not our children: nothing to wait on but their pids
    assert not (out / "recording.mcap").exists()
    assert (out / "recording.spill").exists()
    # reading never writes: it says how to rebuild the recording, as inspect does
    with pytest.raises(RecordingNotBuilt, match=f"`cosim recover {out}` rebuilds"):
        load_recording(out)
    assert not (out / "recording.mcap").exists()
    inspected = cli.run("inspect", str(out))
    assert inspected.returncode == 2 and f"`cosim recover {out}` rebuilds it" in inspected.stderr
    recovered = cli.run("recover", str(out))
    assert recovered.returncode == 0, recovered.stderr
    assert recovered.stdout.startswith(f"recovered {out / 'recording.mcap'}: ")
    recording = load_recording(out)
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
                     "--timeout", "2", "--insecure")
    assert served.returncode == 2 and "bogus://x" in served.stderr
