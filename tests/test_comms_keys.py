"""The key space: every key under naza/<robot>/, names validated, keys parsed back."""

from __future__ import annotations

import pytest

from comms.keys import TOPICS, KeyInfo, KeyNameError, Keys, validate_name


def test_default_robot_keys() -> None:
    k = Keys()
    assert k.body_state == "naza/naza/body/state"
    assert k.gait_phase == "naza/naza/gait/phase"
    assert k.leg_status(3) == "naza/naza/leg/3/status"
    assert k.leg_cmd(0) == "naza/naza/leg/0/cmd"
    assert k.leg_sensors(5) == "naza/naza/leg/5/sensors"
    assert k.leg_ref(2) == "naza/naza/leg/2/ref"
    assert k.node_health("host") == "naza/naza/node/host/health"
    assert k.node_info("leg0") == "naza/naza/node/leg0/info"
    assert k.alive("plant") == "naza/naza/alive/plant"
    assert k.any_leg_status == "naza/naza/leg/*/status" and k.any_alive == "naza/naza/alive/*"


def test_every_topic_pattern_matches_a_builder() -> None:
    k = Keys("r1")
    built = {
        "body_state": k.body_state, "gait_phase": k.gait_phase, "leg_status": k.leg_status(7),
        "leg_sensors": k.leg_sensors(7), "leg_cmd": k.leg_cmd(7), "leg_ref": k.leg_ref(7),
        "node_health": k.node_health("n"), "node_info": k.node_info("n"), "liveliness": k.alive("n"),
        "leg_target": k.leg_target(7), "plant_state": k.plant_state, "host_cmd": k.host_cmd,
        "group_sensors": k.group_sensors([3, 4, 5]), "group_cmd": k.group_cmd([3, 4, 5]), "legs_target": k.legs_target,
    }
    assert {t.kind for t in TOPICS} == set(built)
    for t in TOPICS:
        pattern = (t.pattern.replace("<robot>", "r1").replace("<i>", "7").replace("<name>", "n")
                   .replace("<a>-<b>", "3-5"))
        assert pattern == built[t.kind]
        info = k.parse(built[t.kind])
        assert info is not None and info.kind == t.kind


def test_parse() -> None:
    k = Keys("bot")
    assert k.parse("naza/bot/leg/4/cmd") == KeyInfo("leg_cmd", leg=4)
    assert k.parse("naza/bot/node/leg1/health") == KeyInfo("node_health", node="leg1")
    assert k.node_of_alive("naza/bot/alive/leg2") == "leg2"
    assert k.parse("naza/other/leg/4/cmd") is None
    assert k.parse("naza/bot/leg/x/cmd") is None
    assert k.node_of_alive("naza/bot/leg/1/cmd") is None
    assert k.parse("naza/bot/group/0-2/cmd") == KeyInfo("group_cmd", node="0-2")
    assert k.parse("naza/bot/group/2-0/cmd") is None


def test_leg_groups_are_runs_of_consecutive_legs() -> None:
    from comms.keys import KeyNameError, group_chunk

    assert group_chunk([3]) == "3-3" and group_chunk([0, 1, 2]) == "0-2"
    for bad in ([], [0, 2], [2, 1]):
        with pytest.raises(KeyNameError, match="one run of consecutive legs"):
            group_chunk(bad)


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("a/b", r"robot name 'a/b' contains '/'"),
        ("a*", r"robot name 'a\*' contains '\*'"),
        ("$x", r"robot name '\$x' contains '\$'"),
        ("two words", r"robot name 'two words' contains whitespace"),
        ("q?", r"contains '\?'"),
        ("", "robot name must not be empty"),
        ("x" * 65, "longer than 64 characters"),
        (3, "robot name must be a string, got 3"),
    ],
)
def test_bad_robot_names(name: object, match: str) -> None:
    with pytest.raises(KeyNameError, match=match):
        Keys(name)  # type: ignore[arg-type]


def test_bad_node_names_and_leg_indices() -> None:
    k = Keys()
    with pytest.raises(KeyNameError, match=r"node name 'leg 0' contains whitespace"):
        k.alive("leg 0")
    with pytest.raises(KeyNameError, match=r"node name 'a/\*\*' contains '/'"):
        k.node_info("a/**")
    with pytest.raises(KeyNameError, match="leg index must be an integer >= 0, got -1"):
        k.leg_cmd(-1)
    with pytest.raises(KeyNameError, match="leg index must be an integer >= 0, got True"):
        k.leg_cmd(True)
    assert issubclass(KeyNameError, ValueError)
    assert validate_name("leg-0_a.b", "node name") == "leg-0_a.b"
