"""`cosim plot RUN`: a real short run's figures redrawn as png, pdf and svg."""

from __future__ import annotations

import json

import pytest

from cosim.orchestrator.cli import main
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute
from tests.helpers import MOTOR_LOAD

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}


@pytest.fixture(scope="module")
def motor_run(tmp_path_factory):
    exp = load_experiment(MOTOR_LOAD, overrides=["duration=0.3"])
    code, folder, summary = execute(exp, tmp_path_factory.mktemp("run") / "motor",
                                    in_process=True, quiet=True)
    assert code == 0, summary["reason"]
    return folder.path, summary


def test_the_run_itself_draws_its_figures_and_says_why_not_the_others(motor_run):
    folder, summary = motor_run
    assert summary["figures"] == {"tracking": "tracking.png", "motor": "motor.png"}
    assert "reports no end-effector position" in summary["figures_not_drawn"]["path"]
    assert "no participant publishes a prediction" in summary["figures_not_drawn"]["prediction"]
    on_disk = json.loads((folder / "summary.json").read_text())
    assert on_disk["figures"] == summary["figures"]


@pytest.mark.parametrize("fmt", ["png", "pdf", "svg"])
def test_cosim_plot_writes_each_format(motor_run, tmp_path, capsys, fmt):
    folder, _ = motor_run
    out = tmp_path / fmt
    assert main(["plot", str(folder), "--format", fmt, "--dpi", "80", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("tracking", "motor"):
        data = (out / f"{name}.{fmt}").read_bytes()
        assert len(data) > 1000 and data.startswith(MAGIC[fmt]), name
    if fmt == "svg":
        assert b"<svg" in (out / "motor.svg").read_bytes()[:1000]
    assert sorted(p.name for p in out.iterdir()) == [f"motor.{fmt}", f"tracking.{fmt}"]
    assert "no path figure: plant (kind fmu) reports no end-effector position" in printed


def test_cosim_plot_refuses_a_folder_that_is_no_run(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "is not a run folder" in capsys.readouterr().err


def test_cosim_plot_names_a_torn_recording_without_a_traceback(motor_run, tmp_path, capsys):
    import shutil

    run, _ = motor_run
    torn = tmp_path / "torn"
    shutil.copytree(run, torn)
    data = (torn / "recording.mcap").read_bytes()
    (torn / "recording.mcap").write_bytes(data[: len(data) // 2])
    assert main(["plot", str(torn)]) == 1
    err = capsys.readouterr().err
    assert f"error: {torn / 'recording.mcap'} cannot be read: " in err
    assert "truncated?" in err and "Traceback" not in err
