"""A run's credentials files, their modes, their errors, and the access rules they feed."""

from __future__ import annotations

import stat

import pytest

from cosim.services.runtime import bus
from cosim.services.runtime.access import (
    AccessError,
    Credentials,
    RunAccess,
    TlsFiles,
    remove_access,
    run_acl,
)


def test_each_run_draws_its_own_users_and_passwords():
    a, b = RunAccess("r1", ["plant", "controller"]), RunAccess("r1", ["plant", "controller"])
    assert set(a.credentials) == {"orchestrator", "plant", "controller"}
    passwords = [c.password for c in a.credentials.values()]
    assert len(set(passwords)) == 3 and all(len(p) >= 20 for p in passwords)
    assert a.credentials["plant"].password != b.credentials["plant"].password
    assert a.user("plant") != b.user("plant")
    lines = a.dictionary_text().splitlines()
    assert f"{a.user('plant')}:{a.credentials['plant'].password}" in lines


def test_the_access_folder_is_private_and_reads_back(tmp_path):
    access = RunAccess("run-1", ["plant"])
    folder = access.write(tmp_path, adminspace=True)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for item in folder.iterdir():
        assert stat.S_IMODE(item.stat().st_mode) == 0o600, item
    cred = Credentials.read(RunAccess.path(tmp_path, "plant"))
    assert cred == Credentials("run-1", "plant", access.user("plant"),
                               access.credentials["plant"].password, adminspace=True)
    assert not Credentials.read(RunAccess.path(tmp_path, "orchestrator")).adminspace
    remove_access(tmp_path)
    assert not folder.exists()


@pytest.mark.parametrize("text, message", [
    ("not json", "is not JSON"),
    ("[1, 2]", "does not hold a JSON object"),
    ('{"run_id": "r", "name": "plant", "user": "u"}', "has no 'password'"),
])
def test_a_bad_credentials_file_is_named_with_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "plant.json"
    path.write_text(text)
    with pytest.raises(AccessError, match=message) as err:
        Credentials.read(path)
    assert str(path) in str(err.value)
    with pytest.raises(AccessError, match="cannot read the credentials file"):
        Credentials.read(tmp_path / "missing.json")


def test_a_tls_folder_without_a_file_says_which_and_how_to_make_one(tmp_path):
    (tmp_path / "ca.pem").write_text("x")
    with pytest.raises(AccessError, match=r"plant/cert.pem is missing .*make-test-ca.sh"):
        TlsFiles.from_folder(tmp_path, "plant")


def _allowed(acl: dict, user: str, message: str, flow: str = "ingress") -> set[str]:
    subjects = {s["id"] for s in acl["subjects"] if user in s["usernames"]}
    rules = {r for p in acl["policies"] if subjects & set(p["subjects"]) for r in p["rules"]}
    return {key for r in acl["rules"] if r["id"] in rules and message in r["messages"]
            and flow in r["flows"] for key in r["key_exprs"]}


def test_a_participant_may_put_only_on_what_it_produces_and_hear_only_its_inbox():
    keys = bus.Keys("r")
    acl = run_acl("r", {"orchestrator": "o", "plant": "p", "controller": "c"},
                  {"plant": [keys.data("controller", "plant", "state")],
                   "controller": [keys.data("plant", "controller", "command")]})
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert _allowed(acl, "c", "put") == {keys.data("plant", "controller", "command"),
                                         keys.up("controller"), keys.warmup("controller")}
    assert _allowed(acl, "c", "declare_subscriber") == {keys.inbox("controller")}
    assert _allowed(acl, "p", "query") == {keys.delivered(), bus.Keys.lobby("r", "plant")}
    # the operator's credentials only ask; nobody may ask the admin space
    assert _allowed(acl, "o", "put") == set()
    assert not any(key.startswith("@") for r in acl["rules"] for key in r["key_exprs"])
    with_probe = run_acl("r", {"orchestrator": "o", "plant": "p"}, {"plant": []},
                         adminspace=True)
    assert _allowed(with_probe, "p", "query") == {keys.delivered(),
                                                  bus.Keys.lobby("r", "plant")}
    assert "@/**" in _allowed(with_probe, "p", "query", "egress")


def test_with_tls_the_certificate_name_must_match_too():
    acl = run_acl("r", {"orchestrator": "o", "plant": "p"}, {"plant": []}, {"plant": "plant"})
    plant = next(s for s in acl["subjects"] if s["usernames"] == ["p"])
    assert plant["cert_common_names"] == ["plant"]


def test_a_groups_user_holds_the_union_of_its_members_rules_and_nothing_else():
    keys = bus.Keys("r")
    # plant and motor share process "actuated" (user "a"); the controller is alone ("c")
    acl = run_acl("r", {"orchestrator": "o", "plant": "a", "motor": "a", "controller": "c"},
                  {"plant": [keys.data("controller", "plant", "state")],
                   "motor": [],
                   "controller": [keys.data("plant", "controller", "command")]},
                  lobby={"plant": "actuated", "motor": "actuated"})
    assert [s["usernames"] for s in acl["subjects"]].count(["a"]) == 1
    assert _allowed(acl, "a", "put") == {keys.data("controller", "plant", "state"),
                                         keys.up("plant"), keys.up("motor"),
                                         keys.warmup("plant"), keys.warmup("motor")}
    assert _allowed(acl, "a", "declare_subscriber") == {keys.inbox("plant"),
                                                        keys.inbox("motor")}
    assert bus.Keys.lobby("r", "actuated") in _allowed(acl, "a", "query")
    assert bus.Keys.lobby("r", "plant") not in _allowed(acl, "a", "query")
    assert keys.up("controller") not in _allowed(acl, "a", "put")


def _allowed_cn(acl: dict, name: str, message: str, flow: str = "ingress") -> set[str]:
    subjects = {s["id"] for s in acl["subjects"] if name in s["cert_common_names"]}
    rules = {r for p in acl["policies"] if subjects & set(p["subjects"]) for r in p["rules"]}
    return {key for r in acl["rules"] if r["id"] in rules and message in r["messages"]
            and flow in r["flows"] for key in r["key_exprs"]}


def _motor_arm(*overrides: str):
    from cosim.orchestrator.config import load_experiment
    from tests.helpers import ROOT

    return load_experiment(ROOT / "experiments" / "motor_arm2.toml", overrides=list(overrides))


def test_in_a_mesh_a_process_takes_from_each_neighbour_only_its_links_outputs():
    from cosim.orchestrator.serve import mesh_rules

    keys = bus.Keys("r")
    # plant and motor in process "actuated"; the controller alone
    exp = _motor_arm('placement.actuated=["plant", "motor"]')
    actuated = mesh_rules(exp, "r", "actuated")
    controller = mesh_rules(exp, "r", "controller")
    for acl in (actuated, controller):
        assert acl["enabled"] and acl["default_permission"] == "deny"
        assert all("usernames" not in s for s in acl["subjects"])  # certificates only
    # the controller's command reaches the group on its lead's inbox; nothing else of it
    lead = exp.lead_of("motor")
    assert _allowed_cn(actuated, "controller", "put") == {
        keys.data(lead, "controller", "command")}
    assert _allowed_cn(actuated, "controller", "declare_subscriber") == {
        keys.inbox("controller")}
    assert _allowed_cn(controller, "actuated", "put") == {keys.data("controller", "plant",
                                                                   "state")}
    assert _allowed_cn(controller, "actuated", "declare_subscriber") == {
        keys.inbox(lead)}
    for acl, neighbour in ((actuated, "controller"), (controller, "actuated")):
        for message in ("query", "reply", "declare_queryable", "liveliness_token"):
            assert _allowed_cn(acl, neighbour, message) == set(), message
    # the orchestrator may send control and ask; nobody else has a subject at all
    assert "cosim/r/**" in _allowed_cn(actuated, "orchestrator", "put")
    names = {n for s in actuated["subjects"] for n in s["cert_common_names"]}
    assert names == {"orchestrator", "controller"}
    assert not any(k.startswith("@") for r in actuated["rules"] for k in r["key_exprs"])
    probed = mesh_rules(exp, "r", "actuated", adminspace=True)
    assert "@/**" in _allowed_cn(probed, "orchestrator", "query")
    assert "@/**" not in _allowed_cn(probed, "controller", "query")


def test_a_mesh_needs_tls_and_its_run_rules_match_certificates_only():
    keys = bus.Keys("r")
    with pytest.raises(ValueError, match="needs TLS"):
        bus.Security("u", "p", mesh=True)
    with pytest.raises(ValueError, match="cert_names"):
        run_acl("r", {"orchestrator": "o", "plant": "p"}, {"plant": []}, mesh=True)
    acl = run_acl("r", {"orchestrator": "o", "plant": "p"},
                  {"plant": [keys.data("controller", "plant", "state")]},
                  {"plant": "plant"}, mesh=True)
    assert all("usernames" not in s for s in acl["subjects"])
    assert keys.data("controller", "plant", "state") in _allowed_cn(acl, "plant", "put")
    # the operator's tools hold the orchestrator's certificate: its subject is that name
    operator = next(s for s in acl["subjects"] if s["id"] == "s-orchestrator")
    assert operator == {"id": "s-orchestrator", "cert_common_names": ["orchestrator"]}
