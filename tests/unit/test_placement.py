"""[placement]: which participants share a process, checked with key paths; the schedule a
group steps in follows the whole experiment's zero-delay links."""

from __future__ import annotations

import pytest

from cosim.orchestrator.config import load_experiment, load_experiment_text
from cosim.services.registry import get_kind
from cosim.services.runtime.core import Member, schedule
from cosim.services.runtime.params import ExperimentError
from tests.helpers import ROOT

MOTOR_ARM = ROOT / "experiments" / "motor_arm2.toml"


def _load(*overrides: str):
    return load_experiment(MOTOR_ARM, overrides=list(overrides))


def test_without_placement_every_participant_is_a_process_of_its_own():
    exp = _load()
    assert exp.processes() == {"plant": ("plant",), "motor": ("motor",),
                               "controller": ("controller",)}
    assert exp.lead_of("motor") == "motor" and exp.process_of("motor") == "motor"


def test_a_group_hosts_its_members_in_the_experiments_order_and_receives_on_its_lead():
    exp = _load('placement.actuated=["motor", "plant"]')
    assert exp.processes() == {"actuated": ("plant", "motor"), "controller": ("controller",)}
    assert exp.process_of("motor") == "actuated"
    assert exp.lead_of("motor") == "plant" and exp.lead_of("controller") == "controller"


def test_only_the_links_between_two_processes_are_on_the_bus():
    assert {link.name for link in _load().bus_links()} == {"state", "command", "speed",
                                                          "torque"}
    grouped = _load('placement.actuated=["motor", "plant"]')
    assert {link.name for link in grouped.bus_links()} == {"state", "command"}
    assert _load('placement.all=["plant", "motor", "controller"]').bus_links() == []


@pytest.mark.parametrize(("value", "message"), [
    ('["plant", "nobody"]', "unknown participant 'nobody'"),
    ('["plant", "plant"]', "'plant' is already placed in this group"),
    ('[]', "expected a non-empty list of participant names"),
    ('"plant"', "expected a non-empty list of participant names"),
])
def test_a_bad_group_is_named_with_its_key_path(value, message):
    with pytest.raises(ExperimentError) as info:
        _load(f"placement.g={value}")
    assert "placement.g" in str(info.value) and message in str(info.value)


def test_a_participant_in_two_groups_is_refused():
    with pytest.raises(ExperimentError, match="'motor' is already placed in group 'a'"):
        _load('placement.a=["plant", "motor"]', 'placement.b=["motor", "controller"]')


def test_a_group_may_not_take_a_participants_name():
    with pytest.raises(ExperimentError, match="'plant' is a participant's name"):
        _load('placement.plant=["plant", "motor"]')


def test_a_group_name_must_be_a_key_chunk():
    with pytest.raises(ExperimentError, match="group names start with a letter"):
        _load('placement."my group"=["plant", "motor"]')


CHAIN = """
dt = 0.001
steps = 10
[participants.hub]
kind = "benchmarks.relay:KIND"
hub = true
inputs = 1
[participants.x]
kind = "benchmarks.relay:KIND"
[participants.y]
kind = "benchmarks.relay:KIND"
[participants.z]
kind = "benchmarks.relay:KIND"
[links.a]
from = "hub.out"
to = "z.in"
[links.b]
from = "z.out"
to = "y.in"
[links.c]
from = "y.out"
to = "x.in"
[links.d]
from = "x.out"
to = "hub.in0"
"""


def test_a_group_steps_its_members_in_the_whole_experiments_feedthrough_order():
    # z -> y -> x with y in another process: the group {x, z} must step z first, or x
    # would wait for y, which waits for z, which the group never reaches.
    exp = load_experiment_text(CHAIN, base_dir=ROOT, source="chain.toml",
                               overrides=['placement.xz=["x", "z"]'])
    assert exp.processes()["xz"] == ("x", "z")
    members = {}
    for name in exp.processes()["xz"]:
        cfg = exp.participants[name]
        members[name] = Member(exp, name, get_kind(cfg.kind).build(cfg.params,
                                                                   exp.context(name)), [])
    assert [m.name for _, m in schedule(exp, members)] == ["z", "x"]
