"""Hypothesis strategies producing valid messages of every type (shared by schema tests)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from schemas.messages import (
    AgentStatus,
    BodyState,
    Clock,
    EStop,
    Goal,
    LaserScan,
    Message,
    MocapBody,
    MocapFrame,
    PlanInfo,
    Pose2D,
    ProcessStatus,
    SimEvent,
    Twist2D,
    WorldState,
)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
nonneg = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)
positive = st.floats(min_value=1e-6, max_value=1e3, allow_nan=False)
stamps = st.floats(min_value=0.0, max_value=1e9, allow_nan=False)
ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
text = st.text(max_size=40)
counts = st.dictionaries(st.text(max_size=64), st.integers(0, 2**40), max_size=64)


@st.composite
def laser_scans(draw: st.DrawFn) -> LaserScan:
    n = draw(st.integers(1, 512))
    angle_min = draw(st.floats(-math.pi, math.pi))
    inc = draw(positive) if n == 1 else draw(st.floats(1e-4, 2.0 * math.pi)) / (n - 1)
    ranges = draw(hnp.arrays(np.float32, n, elements=st.floats(width=32)))
    rmin = draw(st.floats(0.0, 1.0))
    return LaserScan(
        stamp=draw(stamps), frame_id=draw(text), angle_min=angle_min,
        angle_max=angle_min + inc * (n - 1), angle_increment=inc,
        time_increment=draw(finite), scan_time=draw(nonneg), range_min=rmin,  # ti: signed
        range_max=rmin + draw(positive), ranges=ranges,
    )


@st.composite
def plan_infos(draw: st.DrawFn) -> PlanInfo:
    n = draw(st.integers(0, 400))
    f32 = st.floats(-10.0, 10.0, width=32)
    return PlanInfo(
        stamp=draw(stamps), seq=draw(st.integers(0, 2**40)), pose_x=draw(finite),
        pose_y=draw(finite), pose_yaw=draw(finite), waypoint_x=draw(finite),
        waypoint_y=draw(finite), radius=draw(nonneg),
        mode=draw(st.sampled_from(["forward", "reverse"])),
        status=draw(st.sampled_from(["ok", "latched", "holding", "margin_relaxed", "stalled",
                                      "escape", "dodge"])),
        directions=draw(hnp.arrays(np.float32, n, elements=f32)),
        D=draw(hnp.arrays(np.float32, n, elements=st.floats(0.0, 8.0, width=32))),
        compute_ms=draw(nonneg), n_moving=draw(st.integers(0, 1000)),
    )


mocap_bodies = st.builds(MocapBody, name=st.text(min_size=1, max_size=20), x=finite, y=finite,
                         z=finite, yaw=finite, occluded=st.booleans())
body_states = st.builds(BodyState, id=ids, kind=st.sampled_from(["robot", "human"]), x=finite,
                        y=finite, yaw=finite, v=finite, omega=finite, vx=finite, vy=finite,
                        radius=positive)
optional = st.none() | finite

STRATEGIES: dict[type[Message], st.SearchStrategy[Message]] = {
    LaserScan: laser_scans(),
    Pose2D: st.builds(Pose2D, stamp=stamps, frame_id=text, x=finite, y=finite, yaw=finite),
    Twist2D: st.builds(Twist2D, stamp=stamps, frame_id=text, v=finite, omega=finite,
                       answers_stamp=st.none() | stamps, plan_stamp=st.none() | stamps,
                       stop_by=st.none() | stamps),
    Goal: st.builds(Goal, stamp=stamps, x=finite, y=finite, tolerance=positive),
    PlanInfo: plan_infos(),
    AgentStatus: st.builds(
        AgentStatus, stamp=stamps, robot_id=ids,
        state=st.sampled_from(["waiting", "navigating", "holding", "arrived", "stale", "estop"]),
        goal_x=optional, goal_y=optional, distance_to_goal=st.none() | nonneg, speed=nonneg,
        plans=st.integers(0, 2**40), compute_ms_median=nonneg, compute_ms_p99=nonneg,
        latency_ms_median=nonneg, latency_ms_p99=nonneg, deadline_misses=st.integers(0, 2**31),
        rejected=st.dictionaries(st.text(max_size=20), st.integers(0, 2**31), max_size=6),
        outside_disc_at_adoption=st.integers(0, 2**31), braking_commands=st.integers(0, 2**31),
        stops_towards_people=st.integers(0, 2**31)),
    ProcessStatus: st.builds(
        ProcessStatus, stamp=stamps, process=ids, uptime_s=nonneg,
        received=counts, rejected=counts, published=counts),
    MocapFrame: st.builds(MocapFrame, stamp=stamps, frame_number=st.integers(0, 2**40),
                          bodies=st.lists(mocap_bodies, max_size=8)),
    WorldState: st.builds(WorldState, stamp=stamps, step=st.integers(0, 2**40),
                          bodies=st.lists(body_states, max_size=8)),
    SimEvent: st.builds(
        SimEvent, stamp=stamps,
        kind=st.sampled_from(["collision", "arrived", "joined", "left", "finished", "timeout"]),
        a=st.text(max_size=30), b=st.none() | st.text(max_size=30), value=optional, detail=text),
    Clock: st.builds(Clock, stamp=stamps, step=st.integers(0, 2**40), lockstep=st.booleans()),
    EStop: st.builds(EStop, stamp=stamps, engaged=st.booleans(), reason=text),
}
