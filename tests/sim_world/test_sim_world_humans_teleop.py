"""The teleop human's logic without I/O: keys, scripts, the spawn request."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.codec import decode, encode
from schemas.keys import KeySpace
from schemas.messages import WorldState
from sim_world.errors import WorldConfigError
from sim_world.people.teleop import (
    KeyTeleop,
    Script,
    parse_script,
    read_spawn_request,
    script_command,
    spawn_key,
    spawn_request,
    split_keys,
)

TELEOP = KeyTeleop(v_max=1.2, w_max=4.0)


def press_all(keys: str):
    state = TELEOP.initial()
    for key in split_keys(keys):
        state = TELEOP.press(state, key)
    return state


def test_drive_keys_latch_a_direction_and_arrows_match_wasd():
    assert press_all("w").command == (0.5, 0.0)
    assert press_all("\x1b[A").command == (0.5, 0.0)
    assert press_all("s").command == press_all("\x1b[B").command == (-0.5, 0.0)
    assert press_all("a").command == press_all("\x1b[D").command == (0.0, 1.0)
    assert press_all("d").command == press_all("\x1b[C").command == (0.0, -1.0)
    assert press_all("wxyz!").command == (0.5, 0.0)  # unknown keys change nothing
    assert press_all("w ").command == (0.0, 0.0) and press_all("wk").command == (0.0, 0.0)
    assert press_all("wq").quit and press_all("wq").command == (0.0, 0.0)
    assert press_all("\x03").quit  # Ctrl-C typed in cbreak mode


def test_speed_keys_step_by_ten_percent_within_limits():
    assert press_all("+w").command[0] == pytest.approx(0.55)
    assert press_all("-w").command[0] == pytest.approx(0.5 / 1.1)
    assert press_all("+" * 50 + "w").command[0] == pytest.approx(1.2)  # capped at v_max
    assert press_all("]" * 50 + "a").command[1] == pytest.approx(4.0)
    assert press_all("[a").command[1] == pytest.approx(1.0 / 1.1)
    assert "v +0.55 m/s" in press_all("+w").status("h1")
    with pytest.raises(WorldConfigError):
        KeyTeleop(v_max=0.0, w_max=1.0)


def test_split_keys_keeps_arrow_sequences_whole():
    assert split_keys("w\x1b[Aq") == ["w", "\x1b[A", "q"]
    assert split_keys("\x1b") == ["\x1b"]  # a lone escape is a key, not a crash


def test_timed_script_holds_each_row_until_the_next():
    script = parse_script("# walk\n0 0 0\n1.0 0.5 0.1  # go\n\n3 0 0\n")
    assert script.timed == ((0.0, 0.0, 0.0), (1.0, 0.5, 0.1), (3.0, 0.0, 0.0))
    assert script_command(script, 0.5, None, 0)[:2] == (0.0, 0.0)
    assert script_command(script, 1.0, None, 0)[:2] == (0.5, 0.1)
    assert script_command(script, 2.99, None, 0)[:2] == (0.5, 0.1)
    assert script_command(script, 3.0, None, 0) == (0.0, 0.0, 0, True)
    assert script_command(parse_script("2 1 0"), 1.0, None, 0) == (0.0, 0.0, 0, False)


@pytest.mark.parametrize("text, problem", [
    ("0 1", "expected 't v omega'"),
    ("1 0 0\n0 0 0", "non-decreasing"),
    ("0 a 0", "not a number"),
    ("0 inf 0", "finite"),
    ("waypoint 1 2\n0 0 0", "mixes"),
    ("waypoint 1", "waypoint x y"),
    ("waypoint 1 2 0", "speed must be > 0"),
    ("# nothing", "no commands"),
])
def test_bad_scripts_name_the_line(text, problem):
    with pytest.raises(WorldConfigError, match=problem):
        parse_script(text, "walk.txt")


def test_waypoint_script_walks_a_unicycle_to_each_point_in_turn():
    script = parse_script("waypoint 2 0 0.5\nwaypoint 2 2\n")
    assert script.waypoints == ((2.0, 0.0, 0.5), (2.0, 2.0, 0.8))
    x, y, yaw, index, dt = 0.0, 0.0, math.pi / 2, 0, 0.01
    done = False
    steps = 0
    while not done and steps < 5000:
        v, w, index, done = script_command(script, steps * dt, (x, y, yaw), index)
        assert v >= 0.0
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + w * dt
        steps += 1
    assert done and math.hypot(x - 2.0, y - 2.0) <= 0.1
    assert script_command(script, 0.0, None, 0)[:2] == (0.0, 0.0)  # no pose yet: stand


@settings(max_examples=100, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-3.14, 3.14),
       st.floats(0.01, 2.0), st.booleans())
def test_spawn_request_survives_the_codec(x, y, yaw, radius, free):
    spawn = None if free else (x, y, yaw)
    msg = decode(encode(spawn_request("h3", radius, spawn)), WorldState)
    pose, r = read_spawn_request(msg, "h3")
    assert r == radius and pose == spawn
    with pytest.raises(WorldConfigError, match="h4"):
        read_spawn_request(msg, "h4")


def test_spawn_key_lives_under_the_humans_own_prefix():
    assert spawn_key(KeySpace("lab/s1"), "h1") == "lab/s1/human/h1/spawn"
    assert Script().timed == ()
