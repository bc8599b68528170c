"""The secured mesh (`--tls DIR --mesh`): participants linked directly over mutual TLS, each
enforcing its own access rules; the same values as in-process, and no way in for a
neighbour's forgeries or a stranger's certificate."""

from __future__ import annotations

import json
import threading
import time

from cosim.messages.recording import load_recording
from cosim.orchestrator.config import load_experiment
from cosim.orchestrator.run import execute
from cosim.services.runtime import access, bus
from tests.helpers import (
    PATIENCE,
    ROOT,
    LineWatcher,
    arm_experiment,
    finished,
    same_values,
)
from tests.integration.test_security import STEPS, _clean_run_equals, _forgeries, _make_ca

EXPERIMENTS = ROOT / "experiments"


def _peers_of(summary: dict) -> dict[str, float]:
    return {name: info.get("zenoh_peers", 0.0) for name, info in
            summary["participants"].items()}


def test_motor_arm_in_a_mesh_records_what_it_records_in_process(tmp_path):
    tls = tmp_path / "tls"
    _make_ca(tls, "plant", "motor", "controller", "actuated")
    reference = None
    for label, groups in {"in-process": [], "separate": [],
                          "plant-motor": ['placement.actuated=["plant", "motor"]']}.items():
        exp = load_experiment(EXPERIMENTS / "motor_arm2.toml",
                              overrides=["duration=0.5", *groups])
        code, folder, summary = execute(exp, tmp_path / label, quiet=True,
                                        in_process=label == "in-process",
                                        tls=None if label == "in-process" else tls,
                                        mesh=label != "in-process")
        assert code == 0, summary["reason"]
        recording = load_recording(folder.path)
        if reference is None:
            reference = recording
            continue
        same_values(reference, recording)
        # each process is linked to the orchestrator and to every process it trades data
        # with: here, everyone with everyone (a star's clients have no peers at all)
        processes = len(exp.processes())
        assert set(_peers_of(summary).values()) == {float(processes)}, (label, summary)


def _mesh_peer(tls, name: str, endpoint: str):
    """A peer session with ``name``'s certificate that listens and links to whoever the
    orchestrator's gossip names, as a participant of the mesh would."""
    files = access.TlsFiles.from_folder(tls, name)
    return bus.open_session(["tls/127.0.0.1:0"], [endpoint],
                            bus.Security("", "", tls=files, mesh=True))


def _await_links(session, count: int, what: str) -> None:
    deadline = time.monotonic() + PATIENCE
    while len(list(session.info.peers_zid())) < count:
        assert time.monotonic() < deadline, f"{what} never linked to {count} peers"
        time.sleep(0.05)  # gossip: nothing to wait on but the links themselves


def test_in_a_mesh_neither_a_neighbour_nor_a_stranger_can_touch_another_participant(
        tmp_path, cli):
    tls = tmp_path / "tls"
    _make_ca(tls, "plant", "controller", "mallory")  # mallory: signed by the run's own CA
    path = arm_experiment(tmp_path, steps=STEPS, mode="realtime")
    out = tmp_path / "run"
    proc = cli.start("run", str(path), "--out", str(out), "--tls", str(tls), "--mesh")
    watcher = LineWatcher(proc.stderr)
    _, match = watcher.wait_for(r"run (\S+): orchestrator on (tls/\S+)")
    run_id, endpoint = match.group(1), match.group(2)
    for name in ("controller", "plant"):
        watcher.wait_for(rf"{name} is ready")
    keys = bus.Keys(run_id)
    # The controller's own certificate, a second time: the plant accepts the link (it is
    # the controller's) but only the controller's commands from it; and mallory's.
    # Each twice: one session forges, one listens (a session hears its own puts).
    insider, insider_ears = (_mesh_peer(tls, "controller", endpoint) for _ in range(2))
    stranger, stranger_ears = (_mesh_peer(tls, "mallory", endpoint) for _ in range(2))
    heard: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def hear(sample) -> None:
        with lock:
            heard.append((str(sample.key_expr), sample.payload.to_bytes()))

    try:
        # All link to the orchestrator and, by its gossip, to the plant and the
        # controller directly: what follows is refused by the participants' own rules,
        # not for want of a link.
        for session, what in ((insider, "the insider"), (insider_ears, "the insider"),
                              (stranger, "the stranger"), (stranger_ears, "the stranger")):
            _await_links(session, 3, what)
        # (the insider is the controller as far as anyone can tell: the controller's own
        # inbox it may hear; the plant's it may not)
        insider_ears.declare_subscriber(keys.inbox("plant"), hear)
        for inbox in ("plant", "controller"):
            stranger_ears.declare_subscriber(keys.inbox(inbox), hear)
        forged = {True: _forgeries(run_id, as_controller=True),
                  False: _forgeries(run_id, as_controller=False)}
        for key, payload in forged[True]:
            insider.put(key, payload)
        for key, payload in forged[False]:
            stranger.put(key, payload)
        for session in (insider, stranger):
            assert list(session.get(keys.status("plant"), timeout=2.0)) == []
            assert list(session.get(bus.Keys.lobby(run_id, "plant"), timeout=2.0)) == []
    finally:
        for session in (insider, insider_ears, stranger, stranger_ears):
            session.close()
    assert finished(proc) == 0, watcher.text()
    # The ears hear the forgers (sessions of the test, linked without rules), and nothing
    # a participant or the orchestrator sent.
    ours = {payload for group in forged.values() for _key, payload in group}
    leaked = sorted({key for key, payload in heard if payload not in ours})
    assert leaked == [], f"a session that is not the consumer heard {leaked}"
    assert heard, "the ears heard nothing at all, not even the forgers: not linked?"
    summary = json.loads((out / "summary.json").read_text())
    assert all(peers >= 2 for peers in _peers_of(summary).values()), summary["participants"]
    _clean_run_equals(out, path, tmp_path)
