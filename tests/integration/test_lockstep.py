"""Lock-step runs through real Zenoh processes: reproducibility, delays, jitter, isolation."""

from __future__ import annotations

import json
import threading
from collections import deque

import numpy as np
import pytest
import zenoh

from cosim.messages.recording import load_recording
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute
from cosim.services.registry import get_kind
from cosim.services.runtime import bus
from cosim.services.runtime.links import LinkFates, VisibleStep
from cosim.services.runtime.participant import InputSample
from tests.helpers import (
    PATIENCE,
    LineWatcher,
    arm_experiment,
    finished,
    pid_alive,
    same_values,
)


def run(path, tmp_path, label, *, in_process=False, overrides=()):
    exp = load_experiment(path, overrides=overrides)
    code, folder, summary = execute(exp, tmp_path / label, in_process=in_process, quiet=True)
    assert code == 0, summary["reason"]
    return exp, load_recording(folder.path), summary


def test_same_experiment_and_seed_twice_record_identical_values(tmp_path):
    path = arm_experiment(tmp_path, steps=300, command_extra='jitter = { dist = "uniform", '
                          'low = 0, high = 3 }\ndrop = 0.1')
    _, first, s1 = run(path, tmp_path, "a")
    _, second, s2 = run(path, tmp_path, "b")
    same_values(first, second)
    assert s1["steps_completed"] == s2["steps_completed"] == 300
    assert first["plant.state"]["q"].shape == (300, 2)


def test_in_process_and_distributed_record_identical_values(tmp_path):
    path = arm_experiment(tmp_path, steps=300, law="computed_torque",
                          state_extra="delay = 2", command_extra='jitter = { dist = '
                          '"exponential", mean = 1.5 }\ndrop = 0.2')
    _, distributed, _ = run(path, tmp_path, "dist")
    _, local, summary = run(path, tmp_path, "local", in_process=True)
    assert summary["execution"] == "in_process"
    same_values(distributed, local)


def reference_loop(exp, delay: int):
    """A plain loop with a d-step delay line on the command: what lock-step must reproduce."""
    plant_cfg = exp.participants["plant"]
    ctrl_cfg = exp.participants["controller"]
    plant = get_kind("mujoco").build(plant_cfg.params, exp.context("plant"))
    ctrl = get_kind("controller").build(ctrl_cfg.params, exp.context("controller"))
    initial = exp.links["command"].initial
    line: deque = deque()
    qs = []
    for k in range(exp.steps):
        state = plant.output(k)["state"]
        qs.append(state.q.copy())
        command = ctrl.step(k, {"state": InputSample(state, k, 0)})["command"]
        line.append(command)
        if k >= delay:
            sample = InputSample(line.popleft(), k - delay, delay)
        else:
            sample = InputSample(initial, -1, None)
        plant.advance(k, {"command": sample})
    return np.array(qs)


@pytest.mark.parametrize("delay", [0, 1, 5])
def test_link_delay_matches_a_reference_delay_line(tmp_path, delay):
    path = arm_experiment(tmp_path, steps=250, command_extra=f"delay = {delay}")
    exp, recording, _ = run(path, tmp_path, f"d{delay}")
    expected = reference_loop(exp, delay)
    assert recording["plant.state"]["q"].tobytes() == expected.tobytes()


def test_jitter_and_drop_reach_the_consumer_as_their_fates_say(tmp_path):
    extra = 'jitter = { dist = "uniform", low = 0, high = 4 }\ndrop = 0.25'
    path = arm_experiment(tmp_path, steps=600, seed=5, state_extra=extra)
    exp, recording, summary = run(path, tmp_path, "jit")
    link = exp.links["state"]
    visible = VisibleStep(LinkFates(exp.seed, "state", link.delay_steps, link.jitter,
                                    link.drop, 1))
    seen = [visible.at(k) for k in range(exp.steps)]
    ages = [k - j for k, j in enumerate(seen) if j >= 0]
    # what the controller saw, step by step, is in the recording
    saw = recording["controller.in.state"]["values"]
    assert saw[:, 0].tolist() == seen
    assert np.array_equal(saw[:, 1], [k - j if j >= 0 else np.nan for k, j in enumerate(seen)],
                          equal_nan=True)
    stats = summary["participants"]["controller"]
    assert stats["input.state.age_mean"] == pytest.approx(np.mean(ages), rel=1e-12)
    assert stats["input.state.age_max"] == max(ages)
    # an age distribution with drops and up to 4 steps of jitter is never all zeros
    assert max(ages) > 4
    # the controller's desired output is independent of the plant; its command is not: the
    # distributed run equals the in-process run, which uses the same fates
    _, local, _ = run(path, tmp_path, "jit-local", in_process=True)
    same_values(recording, local)


def test_multirate_controller_holds_its_command(tmp_path):
    path = arm_experiment(tmp_path, steps=200, controller_extra="period = 5")
    _, recording, _ = run(path, tmp_path, "mr")
    _, local, _ = run(path, tmp_path, "mr-local", in_process=True)
    same_values(recording, local)
    assert list(recording["controller.command"].k[:3]) == [0, 5, 10]
    assert len(recording["plant.state"]) == 200


def test_strict_mode_gives_the_same_values_as_lockstep(tmp_path):
    path = arm_experiment(tmp_path, steps=150, command_extra="delay = 1")
    _, lockstep, _ = run(path, tmp_path, "ls")
    _, strict, summary = run(path, tmp_path, "strict", overrides=["mode=strict"])
    assert summary["mode"] == "strict"
    same_values(lockstep, strict)


def test_realtime_in_one_process_records_what_lockstep_records(tmp_path):
    # real time in one process flushes its recording every 32 steps, in smaller MCAP chunks
    path = arm_experiment(tmp_path, steps=300, command_extra="delay = 1")
    _, lockstep, _ = run(path, tmp_path, "ls", in_process=True)
    _, paced, summary = run(path, tmp_path, "rt", in_process=True, overrides=["mode=realtime"])
    assert summary["realtime"]["steps_timed"] == 300
    same_values(lockstep, paced)


def test_realtime_mode_paces_the_run_and_counts_overruns(tmp_path):
    path = arm_experiment(tmp_path, steps=300, mode="realtime")
    _, _, summary = run(path, tmp_path, "rt")
    # 300 steps of 1 ms at real-time factor 1 cannot finish faster than 0.3 s
    assert summary["stepping_time_s"] >= 0.3
    assert summary["realtime"]["realtime_factor"] == 1.0
    # an overrun is a step completed more than one step (1 ms) after its wall-clock deadline
    realtime = summary["realtime"]
    assert realtime["overruns"] <= 300
    assert (realtime["overruns"] > 0) == (realtime["max_lag_s"] > 0.001)
    assert realtime["steps_timed"] == 300
    assert realtime["overrun_fraction"] == realtime["overruns"] / 300
    assert realtime["lag_p50_ms"] <= realtime["lag_p99_ms"] <= realtime["lag_p999_ms"]


def test_a_realtime_step_period_longer_than_step_compute_limit_is_not_a_hang(tmp_path, cli):
    # 8 s between step starts, 3 s allowed per step's own code: the in-process watchdog
    # must not count the wait for the clock (it did, and ended the run as hung).
    path = arm_experiment(tmp_path, steps=2, mode="realtime", compute_limit=3.0)
    result = cli.run("run", str(path), "--in-process", "--out", str(tmp_path / "run"), "-q",
                     "--set", "realtime_factor=0.000125")
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps_completed"] == 2 and summary["realtime"]["steps_timed"] == 2


def test_a_realtime_participant_warms_up_zenohs_shared_memory_before_its_hello(tmp_path, cli):
    # Zenoh sets up its shared-memory path at a put over this size, once, at a cost of
    # several ms (node.py, _WARM_UP_PUTS): a real-time participant pays it before the clock
    # runs, with puts over that size before it first speaks to the orchestrator. An
    # --insecure run lets a spectator session on the bus watch every put, in order.
    threshold = json.loads(zenoh.Config().get_json(
        "transport/shared_memory/transport_optimization/message_size_threshold"))
    path = arm_experiment(tmp_path, steps=100, mode="realtime")
    orch = cli.start("run", str(path), "--external", "--insecure", "--out",
                     str(tmp_path / "run"))
    watcher = LineWatcher(orch.stderr)
    _, match = watcher.wait_for(r"run (\S+): orchestrator on (tcp/\S+)")
    run_id, endpoint = match.group(1), match.group(2)
    seen: list[tuple[str, int]] = []
    lock = threading.Lock()

    def heard(sample) -> None:
        with lock:
            seen.append((str(sample.key_expr), len(sample.payload.to_bytes())))

    spectator = bus.open_session([], [endpoint])
    try:
        spectator.declare_subscriber(f"cosim/{run_id}/**", heard)
        # (the spectator's subscription must be known before anyone puts)
        served = []
        for name in ("plant", "controller"):
            served.append(cli.start("serve", name, "--experiment", str(path), "--connect",
                                    endpoint, "--insecure"))
        assert finished(orch) == 0, watcher.text()
        for proc in served:
            assert proc.wait(timeout=PATIENCE) == 0
    finally:
        spectator.close()
    keys = bus.Keys(run_id)
    for name in ("plant", "controller"):
        mine = [(key, size) for key, size in seen if key in (keys.warmup(name), keys.up(name))]
        first_up = [key for key, _ in mine].index(keys.up(name))
        warm_ups = mine[:first_up]
        assert len(warm_ups) >= 2, mine[:5]
        assert all(key == keys.warmup(name) and size > threshold for key, size in warm_ups)


def test_two_concurrent_runs_do_not_see_each_other(tmp_path, cli):
    one = arm_experiment(tmp_path, name="one", steps=1500, seed=1)
    two = arm_experiment(tmp_path, name="two", steps=1500, seed=2, law="computed_torque",
                         command_extra="delay = 3")
    procs = [cli.start("run", str(p), "--out", str(tmp_path / p.stem), "-q") for p in (one, two)]
    for proc in procs:
        out, err = proc.communicate(timeout=PATIENCE)
        assert proc.returncode == 0, err[-2000:]
    for p in (one, two):
        alone = tmp_path / f"{p.stem}-alone"
        code, folder, _ = execute(load_experiment(p), alone, in_process=True, quiet=True)
        assert code == 0
        same_values(load_recording(tmp_path / p.stem), load_recording(folder.path))
        summary = json.loads((tmp_path / p.stem / "summary.json").read_text())
        for info in summary["participants"].values():
            assert info["foreign"] == 0
            assert not pid_alive(info["pid"])


@pytest.mark.parametrize("backlog_limit", [10, 1_000_000], ids=["spill", "memory"])
def test_records_converted_while_stepping_or_read_back_from_the_spill_are_the_same(
        tmp_path, monkeypatch, backlog_limit):
    # The orchestrator turns record batches into MCAP during the run; past its backlog
    # limit the rest is read back from recording.spill. Either way: the in-process values.
    from cosim.orchestrator import distributed

    monkeypatch.setattr(distributed, "BACKLOG_LIMIT", backlog_limit)
    converted = []
    convert = distributed.Orchestrator._convert_backlog

    def counting(self, until):
        converted.append(len(self.backlog))
        convert(self, until)

    monkeypatch.setattr(distributed.Orchestrator, "_convert_backlog", counting)
    path = arm_experiment(tmp_path, steps=2000)
    _, dist, _ = run(path, tmp_path, "dist")
    _, local, _ = run(path, tmp_path, "local", in_process=True)
    same_values(dist, local)
    if backlog_limit == 1_000_000:
        assert converted, "nothing was converted while stepping"
