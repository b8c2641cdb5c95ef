"""Message validation rules, checked against direct computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from schemas.messages import MAX_BEAMS, AgentStatus, LaserScan, PlanInfo, Pose2D, Twist2D


def make_scan(n: int, angle_min: float, inc: float, span: float | None = None) -> LaserScan:
    span = inc * (n - 1) if span is None else span
    return LaserScan(stamp=0.0, angle_min=angle_min, angle_max=angle_min + span,
                     angle_increment=inc, time_increment=0.0, scan_time=0.2, range_min=0.16,
                     range_max=8.0, ranges=np.ones(n, dtype=np.float32))


@given(st.integers(1, MAX_BEAMS), st.floats(-math.pi, math.pi), st.floats(1e-4, 1.0))
@settings(max_examples=100, deadline=None)
def test_angles_match_a_loop(n: int, angle_min: float, inc: float) -> None:
    inc = min(inc, 2 * math.pi / n)
    msg = make_scan(n, angle_min, inc)
    expected = [angle_min + i * inc for i in range(n)]
    assert msg.angles().dtype == np.float64
    np.testing.assert_allclose(msg.angles(), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("steps_off", "ok"), [(0.0, True), (9e-4, True), (-9e-4, True),
                                               (1.2e-3, False), (-1.2e-3, False), (1.0, False)])
def test_scan_length_tolerance_is_a_thousandth_of_a_step(steps_off: float, ok: bool) -> None:
    inc = 2 * math.pi / 360
    span = inc * (359 + steps_off)
    if ok:
        assert make_scan(360, -math.pi, inc, span).ranges.shape == (360,)
    else:
        with pytest.raises(ValidationError, match="do not match"):
            make_scan(360, -math.pi, inc, span)


def test_span_limit_and_order() -> None:
    inc = 2 * math.pi / 360
    make_scan(362, 0.0, inc)  # one turn plus one increment: allowed
    with pytest.raises(ValidationError, match="one turn"):
        make_scan(363, 0.0, inc)
    with pytest.raises(ValidationError, match="angle_max"):
        make_scan(1, 0.0, inc, span=-0.1)
    with pytest.raises(ValidationError):
        make_scan(MAX_BEAMS + 1, 0.0, 1e-4)
    with pytest.raises(ValidationError):
        make_scan(4, 0.0, 0.0)


def test_range_limits() -> None:
    fields = make_scan(4, 0.0, 0.1).model_dump()
    for changes in ({"range_max": 0.16}, {"range_min": -0.1}, {"scan_time": -1.0},
                    {"angle_min": math.nan, "angle_max": math.nan},
                    {"time_increment": math.nan}, {"time_increment": math.inf},
                    {"time_increment": -math.inf}):
        with pytest.raises(ValidationError):
            LaserScan(**{**fields, **changes})


def test_time_increment_is_signed() -> None:
    """Negative: beam times against the beam order (a clockwise spin), a valid scan."""
    fields = make_scan(4, 0.0, 0.1).model_dump()
    for ti in (-0.0005, 0.0, 0.0005):
        assert LaserScan(**{**fields, "time_increment": ti}).time_increment == ti


def test_arrays_are_read_only_copies_of_mutable_input() -> None:
    src = np.array([1.0, 2.0, 3.0, 4.0])  # float64, writable
    msg = LaserScan(stamp=0.0, angle_min=0.0, angle_max=0.3, angle_increment=0.1,
                    time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=8.0, ranges=src)
    src[0] = 99.0
    assert msg.ranges[0] == 1.0 and msg.ranges.dtype == np.float32
    assert not msg.ranges.flags.writeable and msg.ranges.flags.c_contiguous
    with pytest.raises(ValueError):
        msg.ranges.flags.writeable = True
    strided = np.arange(8, dtype=np.float32)[::2]
    again = msg.model_validate({**msg.model_dump(), "ranges": strided})
    np.testing.assert_array_equal(again.ranges, [0.0, 2.0, 4.0, 6.0])


@pytest.mark.parametrize("bad", ["1234", [[1.0, 2.0]], np.array(["a", "b", "c", "d"]),
                                 np.ones((2, 2)), [1.0, "x", 2.0, 3.0], None])
def test_bad_array_inputs(bad: object) -> None:
    with pytest.raises(ValidationError):
        LaserScan(stamp=0.0, angle_min=0.0, angle_max=0.3, angle_increment=0.1,
                  time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=8.0, ranges=bad)


def test_float64_beyond_float32_becomes_inf_without_warning() -> None:
    msg = LaserScan(stamp=0.0, angle_min=0.0, angle_max=0.0, angle_increment=0.1,
                    time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=8.0,
                    ranges=[1e300])
    assert msg.ranges[0] == np.inf


def plan(**changes: object) -> PlanInfo:
    fields: dict[str, object] = dict(
        stamp=0.0, seq=0, pose_x=0.0, pose_y=0.0, pose_yaw=0.0, waypoint_x=0.0, waypoint_y=0.0,
        radius=0.0, mode="forward", status="ok", directions=[0.0, 1.0], D=[0.5, 0.5],
        compute_ms=0.1)
    fields.update(changes)
    return PlanInfo(**fields)


def test_plan_arrays() -> None:
    assert plan().n_moving == 0
    for changes in ({"D": [0.5]}, {"D": [0.5, -0.1]}, {"D": [0.5, math.inf]},
                    {"directions": [0.0, math.nan]}, {"mode": "sideways"}, {"seq": -1}):
        with pytest.raises(ValidationError):
            plan(**changes)


def test_strict_types_and_unknown_keys() -> None:
    with pytest.raises(ValidationError):
        Pose2D(stamp=0.0, x="1.0", y=0.0, yaw=0.0)
    with pytest.raises(ValidationError, match="z"):
        Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0, z=1.0)
    with pytest.raises(ValidationError):
        Twist2D(stamp=0.0, v=0.1, omega=0.0, answers_stamp=-1.0)
    assert Pose2D(stamp=0, x=1, y=2, yaw=3).as_array().tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValidationError):
        Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0).x = 1.0  # type: ignore[misc]


def test_status_ids_and_counts() -> None:
    fields: dict[str, object] = dict(
        stamp=0.0, robot_id="r1", state="waiting", goal_x=None, goal_y=None,
        distance_to_goal=None, speed=0.0, plans=0, compute_ms_median=0.0, compute_ms_p99=0.0,
        latency_ms_median=0.0, latency_ms_p99=0.0, deadline_misses=0, rejected={})
    AgentStatus(**fields)
    for changes in ({"robot_id": "r/1"}, {"robot_id": ""}, {"rejected": {"x": -1}},
                    {"state": "lost"}, {"speed": -0.1}):
        with pytest.raises(ValidationError):
            AgentStatus(**{**fields, **changes})
