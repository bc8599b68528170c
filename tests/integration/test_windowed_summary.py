"""A run's metrics and figures come from its recording read window by window: the same
numbers as from the whole recording, and figures of a long run drawn from every n-th step."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.messages import recording
from cosim.messages.recording import channel_rows, joined_channels, load_recording, read_windows
from cosim.orchestrator import plots
from cosim.orchestrator.cli import main
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.metrics import (
    RunMetrics,
    force_metrics,
    prediction_metrics,
    recording_metrics,
    square_path_metrics,
    torque_metrics,
    tracking_metrics,
)
from cosim.orchestrator.run import execute
from tests.helpers import GP_SMALL, ROOT

# Each experiment exercises one metric family (shortened: what matters is that the
# recording spans many windows of a few hundred records).
RUNS = {
    "quickstart": ("quickstart.toml", ["duration=1.0"]),  # tracking
    "impedance_contact": ("impedance_contact.toml", ["duration=1.0"]),  # force
    "eimc_leg_cuff": ("eimc_leg_cuff.toml", ["duration=1.0"]),  # torque, springs
    "gp_online": ("gp_online.toml", GP_SMALL),  # prediction
    "rmpvdc_guided_square": ("rmpvdc_guided_square.toml", ["duration=1.5"]),  # square path
}


def _whole(exp, channels):
    out = {"tracking": tracking_metrics(exp, channels)}
    for name, value in (("force", force_metrics(channels)), ("torque", torque_metrics(channels)),
                        ("prediction", prediction_metrics(exp, channels)),
                        ("square_path", square_path_metrics(exp, channels))):
        if value:
            out[name] = value
    return out


def _torn(channels, size, drop):
    """Windows of ``size`` steps with ``drop`` left out of every third one, and the same
    rows as one window."""
    last = max(int(c.k.max()) for c in channels.values())
    windows = []
    for i, start in enumerate(range(0, last + 1, size)):
        window = {}
        for name, channel in channels.items():
            if name == drop and i % 3 == 1:
                continue
            rows = (channel.k >= start) & (channel.k < start + size)
            if rows.any():
                window[name] = channel_rows(channel, rows)
        windows.append(window)
    pieces = {}
    for window in windows:
        for name, channel in window.items():
            pieces.setdefault(name, []).append(channel)
    return windows, {name: joined_channels(parts) for name, parts in pieces.items()}


@pytest.mark.parametrize("label", sorted(RUNS))
def test_metrics_read_window_by_window_equal_those_of_the_whole_recording(tmp_path, label,
                                                                         monkeypatch):
    monkeypatch.setattr(recording, "CHUNK_BYTES", 16_384)  # many chunks in a short run
    file, overrides = RUNS[label]
    exp = load_experiment(ROOT / "experiments" / file, overrides=overrides)
    code, folder, summary = execute(exp, tmp_path / label, in_process=True, quiet=True)
    assert code == 0, summary["reason"]
    whole = _whole(exp, load_recording(folder.path))
    assert summary["metrics"] == whole
    # many small windows, cutting through chunks and through the steps of a prediction
    windows = list(read_windows(folder.path, window_records=997))
    assert len(windows) > 5
    assert recording_metrics(exp, folder.path, window_records=997) == whole
    # windows where a channel is missing (a run cut short: the plant one step ahead of the
    # controller, a GP behind its state): the same figures as those rows all at once
    drop = {"quickstart": "controller.desired", "impedance_contact": "surface.sensor",
            "eimc_leg_cuff": "controller.desired", "gp_online": "gp.prediction",
            "rmpvdc_guided_square": "controller.desired"}[label]
    cut, joined = _torn(load_recording(folder.path), size=97, drop=drop)
    fed = RunMetrics(exp)
    for window in cut:
        fed.feed(window)
    assert fed.result() == RunMetrics(exp).feed(joined).result()
    family = {"quickstart": "tracking", "impedance_contact": "force",
              "eimc_leg_cuff": "torque", "gp_online": "prediction",
              "rmpvdc_guided_square": "square_path"}[label]
    assert whole.get(family), f"{label} has no {family} metrics to compare"


def test_figures_of_a_long_run_are_drawn_from_every_nth_step_and_say_so(tmp_path,
                                                                        monkeypatch):
    # 1,000 samples a figure: the 4,000-step quickstart stands for a run 25 times as long
    monkeypatch.setattr(plots, "FIGURE_SAMPLES", 1000)
    exp = load_experiment(ROOT / "experiments" / "quickstart.toml")
    code, folder, summary = execute(exp, tmp_path / "run", in_process=True, quiet=True)
    assert code == 0, summary["reason"]
    assert summary["figures_step_stride"] == 4
    assert summary["figures"]["tracking"] == "tracking.png"
    thinned, stride = plots.thinned_recording(exp, folder.path)
    whole = load_recording(folder.path)
    assert stride == 4
    for name, channel in whole.items():
        kept = thinned[name]
        np.testing.assert_array_equal(kept.k, channel.k[channel.k % 4 == 0])
        for field, column in channel.fields.items():
            if isinstance(column, np.ndarray):
                np.testing.assert_array_equal(kept[field], column[channel.k % 4 == 0])
    assert plots._THINNING.get() == ""  # the caption's note does not outlive the drawing


def test_a_run_that_failed_ends_without_metrics_and_cosim_metrics_computes_them(
        tmp_path, capsys):
    exp = load_experiment(ROOT / "experiments" / "quickstart.toml", overrides=["duration=0.5"])
    code, folder, summary = execute(exp, tmp_path / "run", in_process=True, quiet=True)
    assert code == 0
    # the same folder, as a run that did not complete would leave it
    on_disk = json.loads((folder.path / "summary.json").read_text())
    complete = on_disk.pop("metrics")
    on_disk.update(status="aborted", metrics={},
                   metrics_not_computed="the run did not complete (aborted)")
    (folder.path / "summary.json").write_text(json.dumps(on_disk))
    assert main(["metrics", str(folder.path), "--print-only"]) == 0
    assert json.loads(capsys.readouterr().out) == complete
    assert "metrics_not_computed" in json.loads((folder.path / "summary.json").read_text())
    assert main(["metrics", str(folder.path)]) == 0
    written = json.loads((folder.path / "summary.json").read_text())
    assert written["metrics"] == complete and "metrics_not_computed" not in written


def test_cosim_metrics_names_a_folder_with_only_the_spill(tmp_path, capsys):
    (tmp_path / "recording.spill").write_bytes(b"")
    (tmp_path / "experiment.resolved.toml").write_text("")
    assert main(["metrics", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"`cosim recover {tmp_path}` rebuilds the recording first" in err


def test_a_long_gp_run_still_draws_its_prediction_figure(tmp_path, monkeypatch):
    # thinning keeps the first step of each 4: the state after a prediction is paired first
    monkeypatch.setattr(plots, "FIGURE_SAMPLES", 200)
    exp = load_experiment(ROOT / "experiments" / "gp_online.toml", overrides=GP_SMALL)
    code, folder, summary = execute(exp, tmp_path / "gp", in_process=True, quiet=True)
    assert code == 0, summary["reason"]
    assert summary["figures_step_stride"] == 4
    assert summary["figures"]["prediction"] == "prediction.png", summary["figures_not_drawn"]
    channels, _ = plots.thinned_recording(exp, folder.path)
    pairs = channels.prediction_pairs["gp"]
    steps = summary["metrics"]["prediction"]["gp"]["predicted_steps"]
    assert steps // 4 <= len(pairs) <= steps // 4 + 2
