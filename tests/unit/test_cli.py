"""The command line itself: help on every option, --version, -v anywhere, cosim's logs only."""

from __future__ import annotations

import argparse
import logging

import pytest

from cosim.orchestrator import cli


def test_every_option_of_every_subcommand_has_help():
    missing = [
        f"{parser.prog} {action.dest}"
        for parser in cli.subparsers(cli.build_parser())
        for action in parser._actions
        if not isinstance(action, argparse._SubParsersAction) and not action.help
    ]
    assert missing == []


def test_the_walk_reaches_the_nested_subcommands():
    progs = {parser.prog for parser in cli.subparsers(cli.build_parser())}
    assert {"cosim run", "cosim gp train", "cosim bench lockstep", "cosim fmu build"} <= progs


def test_version_prints_the_installed_version(capsys):
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("cosim 0.")


@pytest.mark.parametrize("argv", [["-v", "run", "x.toml"], ["run", "x.toml", "-v"],
                                  ["run", "-v", "x.toml"], ["inspect", "runs", "--verbose"],
                                  ["gp", "train", "r", "--out", "m.npz", "-v"]])
def test_verbose_is_accepted_before_and_after_the_subcommand(argv):
    assert cli.build_parser().parse_args(argv).verbose is True


def test_without_verbose_it_is_off():
    assert cli.build_parser().parse_args(["run", "x.toml"]).verbose is False


def test_verbose_sets_only_cosims_loggers_to_debug():
    try:
        cli._setup_logging(True)
        assert logging.getLogger("cosim.run").isEnabledFor(logging.DEBUG)
        assert not logging.getLogger("matplotlib").isEnabledFor(logging.DEBUG)
        assert not logging.getLogger("zenoh").isEnabledFor(logging.DEBUG)
    finally:
        logging.getLogger("cosim").setLevel(logging.NOTSET)


@pytest.mark.parametrize("argv, message", [
    (["run", "experiments/quickstart.toml", "--mesh"], "--mesh needs --tls DIR"),
    (["run", "experiments/quickstart.toml", "--mesh", "--tls", "tls", "--in-process"],
     "--in-process has no bus"),
    (["serve", "plant", "--experiment", "experiments/quickstart.toml", "--connect",
      "tcp/127.0.0.1:1", "--mesh", "--insecure"], "--mesh and --insecure exclude"),
    (["serve", "plant", "--experiment", "experiments/quickstart.toml", "--connect",
      "tcp/127.0.0.1:1", "--mesh", "--credentials", "credentials.json", "--timeout", "0"],
     "--mesh needs --tls DIR"),
])
def test_a_mesh_without_tls_or_with_no_bus_is_refused_before_anything_runs(
        argv, message, capsys, tmp_path, monkeypatch):
    from tests.helpers import ROOT

    monkeypatch.chdir(ROOT)
    (tmp_path / "credentials.json").write_text(
        '{"run_id": "r", "name": "plant", "user": "u", "password": "p"}')
    argv = [str(tmp_path / a) if a == "credentials.json" else a for a in argv]
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err
