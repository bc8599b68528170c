"""Summary metrics that mean what they say, on small synthetic recordings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.messages import JointState, array
from cosim.messages.recording import Channel, RecordingWriter, load_recording
from cosim.orchestrator.config import load_experiment, load_experiment_text
from cosim.orchestrator.metrics import (
    controller_settings,
    distance_to_polygon,
    overrides_of,
    square_path_metrics,
    tracking_metrics,
)
from tests.helpers import ROOT, arm_experiment

EXPERIMENTS = ROOT / "experiments"


def _state(q: np.ndarray, ee: np.ndarray) -> JointState:
    return JointState(array(q), array(np.zeros_like(q)), array(np.zeros_like(q)), array(ee))


def _record(folder: Path, dt: float, rows: dict[str, list]) -> dict[str, Channel]:
    """Write each channel's messages (one per step) with RecordingWriter and load them back."""
    folder.mkdir(parents=True, exist_ok=True)
    writer = RecordingWriter(folder / "recording.mcap", dt)
    for channel, bodies in rows.items():
        for k, body in enumerate(bodies):
            writer.add(channel, k, body)
    writer.close()
    return load_recording(folder)


def test_fmu_plant_gets_no_end_effector_metric(tmp_path):
    exp = load_experiment(EXPERIMENTS / "motor_load1.toml", overrides=["duration=0.005"])
    # What the FMU plant sends: q from the FMU and a placeholder end effector; the controller's
    # desired end effector is 0.3 m away from it, as in the real run.
    q = [np.array([0.6 - 0.001 * k]) for k in range(5)]
    channels = _record(tmp_path, exp.dt, {
        "plant.state": [_state(x, np.zeros(3)) for x in q],
        "controller.desired": [_state(np.array([0.6]), np.array([0.3, 0.0, 0.0]))] * 5,
    })
    m = tracking_metrics(exp, channels)["controller"]
    assert "ee_rmse_m" not in m and "ee_max_error_m" not in m
    assert "reports no end-effector position" in m["ee_not_reported"]
    assert m["joint_rmse_rad"] == pytest.approx([math.sqrt(np.mean((0.001 * np.arange(5))**2))])


def test_mujoco_plant_with_a_nan_end_effector_gets_no_end_effector_metric(tmp_path):
    exp = load_experiment(arm_experiment(tmp_path, steps=3))
    good = [_state(np.array([0.2, 0.5]), np.array([0.5, 0.0, 0.2]))] * 3
    nan = [_state(np.array([0.2, 0.5]), np.array([np.nan, 0.0, 0.2]))] * 3
    channels = {
        "plant.state": Channel("plant.state", "JointState", np.arange(3), {
            "q": np.array([s.q for s in nan]), "ee_pos": np.array([s.ee_pos for s in nan])}),
        "controller.desired": Channel("controller.desired", "JointState", np.arange(3), {
            "q": np.array([s.q for s in good]), "ee_pos": np.array([s.ee_pos for s in good])}),
    }
    m = tracking_metrics(exp, channels)["controller"]
    assert "non-finite" in m["ee_not_reported"] and "ee_rmse_m" not in m


def test_mujoco_plant_reports_its_end_effector_error(tmp_path):
    exp = load_experiment(arm_experiment(tmp_path, steps=2))
    channels = _record(tmp_path / "run", exp.dt, {
        "plant.state": [_state(np.array([0.2, 0.5]), np.array([0.5, 0.0, 0.2 + 0.003 * k]))
                        for k in range(2)],
        "controller.desired": [_state(np.array([0.2, 0.5]), np.array([0.5, 0.0, 0.2]))] * 2,
    })
    m = tracking_metrics(exp, channels)["controller"]
    assert m["joints"] == ["joint1", "joint2"]
    assert m["ee_max_error_m"] == pytest.approx(0.003)
    assert m["ee_rmse_m"] == pytest.approx(math.sqrt(0.003**2 / 2))


def test_series_elastic_rotors_are_deflections_not_joint_errors(tmp_path):
    exp = load_experiment(EXPERIMENTS / "eimc_leg_cuff.toml", overrides=["duration=0.003"])
    # q order hip_motor, hip, knee_motor, knee; the rotor's reference is its link's.
    desired = np.array([0.5, 0.5, 0.1, 0.1])
    actual = np.array([0.6, 0.49, 0.08, 0.1])
    channels = _record(tmp_path, exp.dt, {
        "plant.state": [_state(actual, np.zeros(3))] * 3,
        "controller.desired": [_state(desired, np.zeros(3))] * 3,
    })
    m = tracking_metrics(exp, channels)["controller"]
    assert m["joints"] == ["hip", "knee"]
    assert m["joint_rmse_rad"] == pytest.approx([0.01, 0.0])
    spring = m["spring_deflection"]
    assert spring["joints"] == ["hip", "knee"]
    assert spring["mean_rad"] == pytest.approx([0.6 - 0.49, 0.08 - 0.1])
    assert spring["rms_rad"] == pytest.approx([0.11, 0.02])
    assert spring["max_abs_rad"] == pytest.approx([0.11, 0.02])


def test_a_geared_module_deflection_is_the_motor_angle_minus_n_times_the_link(tmp_path):
    # leg_exo_sea: the module sits before a 4:1 stage, so δ = q_motor − 4 q_link
    exp = load_experiment(EXPERIMENTS / "eimc_precision.toml", overrides=["duration=0.003"])
    desired = np.array([0.4, 0.1, 0.8, 0.2])
    actual = np.array([0.41, 0.1, 0.79, 0.2])
    channels = _record(tmp_path, exp.dt, {
        "plant.state": [_state(actual, np.zeros(3))] * 3,
        "controller.desired": [_state(desired, np.zeros(3))] * 3,
    })
    spring = tracking_metrics(exp, channels)["controller"]["spring_deflection"]
    assert spring["mean_rad"] == pytest.approx([0.41 - 4 * 0.1, 0.79 - 4 * 0.2])


def test_distance_to_a_sharp_square_is_to_its_nearest_side():
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=float)
    points = np.array([
        [0.5, 0.0, 0.0],     # on a side
        [0.5, 0.0, 0.5],     # the centre: half a side from all four
        [1.3, 0.0, 1.4],     # beyond a corner: the distance to the corner itself
        [0.5, 0.2, -0.1],    # off the plane and outside
    ])
    np.testing.assert_allclose(distance_to_polygon(points, corners),
                               [0.0, 0.5, 0.5, math.hypot(0.2, 0.1)])


def test_guided_square_distance_per_lap(tmp_path):
    exp = load_experiment(EXPERIMENTS / "rmpvdc_guided_square.toml",
                          overrides=["duration=0.006", "participants.person.path.period=0.004"])
    # The square: centre (0.8, 0, 0.25), side 0.1 in x-z; first lap on its bottom side, then
    # a partial lap 2 cm above the top side.
    ee = [np.array([0.76, 0.0, 0.2])] * 4 + [np.array([0.8, 0.0, 0.32])] * 2
    channels = _record(tmp_path, exp.dt, {
        "plant.state": [_state(np.array([0.0, 0.0]), p) for p in ee],
    })
    laps = square_path_metrics(exp, channels)["person"]["laps"]
    assert [lap["lap"] for lap in laps] == [1, 2]
    assert [lap["complete"] for lap in laps] == [True, False]
    assert [lap["samples"] for lap in laps] == [4, 2]
    assert laps[0]["max_m"] == pytest.approx(0.0, abs=1e-12)
    assert laps[1]["rms_m"] == pytest.approx(0.02)


def test_no_square_metric_without_a_guiding_person(tmp_path):
    exp = load_experiment(arm_experiment(tmp_path, steps=2))
    channels = {"plant.state": Channel("plant.state", "JointState", np.arange(2),
                                       {"ee_pos": np.zeros((2, 3)), "q": np.zeros((2, 2))})}
    assert square_path_metrics(exp, channels) == {}


def test_overrides_are_what_set_and_seed_changed(tmp_path):
    path = arm_experiment(tmp_path, seed=1)
    exp = load_experiment(path, overrides=["links.command.delay=3",
                                           "participants.controller.kp=[10.0, 20.0]",
                                           "seed=1"], seed=7)
    assert overrides_of(exp) == {"seed": 7, "links.command.delay": 3,
                                 "participants.controller.kp": [10.0, 20.0]}
    assert overrides_of(load_experiment(path)) == {}


def test_overrides_unknown_without_the_experiment_file():
    text = (EXPERIMENTS / "quickstart.toml").read_text()
    exp = load_experiment_text(text, base_dir=EXPERIMENTS, source="<no such file>.toml")
    assert overrides_of(exp) is None


def test_controller_settings_are_the_parsed_law_and_gains(tmp_path):
    exp = load_experiment(arm_experiment(tmp_path, law="pd"),
                          overrides=["participants.controller.kp=[10.0, 20.0]"])
    settings = controller_settings(exp)["controller"]
    assert settings["law"] == "pd"
    assert settings["kp"] == [10.0, 20.0]
    assert settings["model"] == "atdic_arm"
    assert len(settings["kd"]) == 2


def test_series_statistics_do_not_depend_on_how_the_rows_were_cut():
    from cosim.orchestrator.metrics import SERIES_BLOCK, Series

    rng = np.random.default_rng(7)
    rows = rng.normal(size=(3 * SERIES_BLOCK + 123, 2)) * [1.0, 1e-6] + [0.5, -2.0]
    whole, cut = Series(2), Series(2)
    whole.add(rows)
    start = 0
    for size in rng.integers(1, 5000, size=200):
        cut.add(rows[start:start + size])
        start += size
        if start >= len(rows):
            break
    cut.add(rows[start:])
    assert cut.count == whole.count == len(rows)
    for stat in ("mean", "rms", "mean_abs", "max", "max_abs"):
        a, b = getattr(whole, stat)(), getattr(cut, stat)()
        assert a.tobytes() == b.tobytes(), stat  # bit for bit
    np.testing.assert_allclose(whole.mean(), rows.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(whole.rms(), np.sqrt(np.mean(rows**2, axis=0)), rtol=1e-13)
    np.testing.assert_array_equal(whole.max_abs(), np.abs(rows).max(axis=0))
    np.testing.assert_array_equal(whole.last, rows[-1])
