"""Key builders and parsers."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.errors import SchemaError
from schemas.keys import ROBOT_TOPICS, KeySpace, validate_id, validate_namespace

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
namespaces = st.lists(ids, min_size=1, max_size=3).map("/".join)


def test_builders_match_the_design_table() -> None:
    k = KeySpace("insetnav")
    assert k.robot_scan("r1") == "insetnav/robot/r1/scan"
    assert k.robot_pose("r1") == "insetnav/robot/r1/pose"
    assert k.robot_goal("r1") == "insetnav/robot/r1/goal"
    assert k.robot_cmd_vel("r1") == "insetnav/robot/r1/cmd_vel"
    assert k.robot_plan("r1") == "insetnav/robot/r1/plan"
    assert k.robot_status("r1") == "insetnav/robot/r1/status"
    assert k.robot_estop("r1") == "insetnav/robot/r1/estop"
    assert k.robot_prefix("r1") == "insetnav/robot/r1"
    assert k.human_cmd_vel("h1") == "insetnav/human/h1/cmd_vel"
    assert k.estop() == "insetnav/estop"
    assert k.mocap_frame() == "insetnav/mocap/frame"
    assert (k.sim_state(), k.sim_events(), k.sim_clock()) == (
        "insetnav/sim/state", "insetnav/sim/events", "insetnav/sim/clock")
    assert (k.sim_status(), k.mocap_status()) == ("insetnav/sim/status", "insetnav/mocap/status")
    assert k.alive("agent", "r1") == "insetnav/alive/agent/r1"
    assert k.alive_all() == "insetnav/alive/**"
    assert KeySpace().ns == "insetnav"


@given(namespaces, ids, st.sampled_from(sorted(ROBOT_TOPICS)))
@settings(max_examples=200, deadline=None)
def test_robot_keys_round_trip(ns: str, robot_id: str, topic: str) -> None:
    k = KeySpace(ns)
    key = k.robot(robot_id, topic)  # type: ignore[arg-type]
    assert key == f"{ns}/robot/{robot_id}/{topic}"
    assert k.robot_id_of(key) == robot_id
    assert k.robot_id_of(k.robot_prefix(robot_id)) == robot_id
    assert k.parse_alive(key) is None


@given(namespaces, ids, ids)
@settings(max_examples=200, deadline=None)
def test_alive_round_trip(ns: str, role: str, entity: str) -> None:
    k = KeySpace(ns)
    assert k.parse_alive(k.alive(role, entity)) == (role, entity)
    assert k.robot_id_of(k.alive(role, entity)) is None


def test_parsers_reject_foreign_keys() -> None:
    k = KeySpace("lab/s1")
    for key in ("lab/s1/robot/r1/cmd", "lab/s1/robot/r1/scan/x", "lab/s2/robot/r1/scan",
                "lab/s1/human/h1/cmd_vel", "lab/s1/robot/r*/scan", "lab/s1/robot", "lab/s1",
                "lab/s1robot/r1/scan"):
        assert k.robot_id_of(key) is None, key
    for key in ("lab/s1/alive/agent", "lab/s1/alive/agent/r1/x", "lab/s1/alive/**",
                "other/alive/agent/r1"):
        assert k.parse_alive(key) is None, key


@pytest.mark.parametrize("bad", ["", "a/b", "r*", "r 1", "**", "a" * 65, "é", "$*", 5, None])
def test_bad_ids_rejected(bad: object) -> None:
    with pytest.raises(SchemaError):
        validate_id(bad)
    k = KeySpace()
    for build in (k.robot_scan, k.robot_prefix, k.human_cmd_vel):
        with pytest.raises(SchemaError):
            build(bad)  # type: ignore[arg-type]
    with pytest.raises(SchemaError):
        k.alive("agent", bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", ["", "/insetnav", "insetnav/", "a//b", "a/*", "a b", 3])
def test_bad_namespaces_rejected(bad: object) -> None:
    with pytest.raises(SchemaError):
        validate_namespace(bad)
    with pytest.raises(SchemaError):
        KeySpace(bad)  # type: ignore[arg-type]


def test_unknown_topic_rejected() -> None:
    with pytest.raises(SchemaError, match="topic"):
        KeySpace().robot("r1", "odom")  # type: ignore[arg-type]
    assert validate_id("r-1_A") == "r-1_A"
