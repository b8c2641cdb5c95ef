"""AgentRuntime: the robot moves only on a fresh plan and a fresh pose; bad input is counted."""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from agent.params import NavigatorParams
from agent.runtime import AgentRuntime
from schemas.messages import EStop, Goal, LaserScan, Pose2D

BEAMS = 360
INC = 2 * math.pi / BEAMS


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def scan(stamp: float, ranges: np.ndarray | None = None) -> LaserScan:
    r = np.full(BEAMS, 3.0, dtype=np.float32) if ranges is None else ranges.astype(np.float32)
    return LaserScan(stamp=stamp, angle_min=-math.pi, angle_max=-math.pi + (BEAMS - 1) * INC,
                     angle_increment=INC, time_increment=0.0, scan_time=0.2, range_min=0.16,
                     range_max=8.0, ranges=r)


def pose(stamp: float, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Pose2D:
    return Pose2D(stamp=stamp, x=x, y=y, yaw=yaw)


def moving(cmd) -> bool:
    return cmd.v != 0.0 or cmd.omega != 0.0


@pytest.fixture
def rt() -> AgentRuntime:
    return AgentRuntime("r1", NavigatorParams(), FakeClock(), goal=(2.0, 0.5))


def test_moves_on_fresh_plan_and_pose(rt):
    rt.on_pose(pose(0.0))
    plan = rt.on_scan(scan(0.0))
    assert plan is not None and plan.status in ("ok", "latched")
    cmd, _ = rt.on_pose(pose(0.01))
    assert moving(cmd) and cmd.answers_stamp == 0.01


def test_no_goal_no_motion():
    rt = AgentRuntime("r1", NavigatorParams(), FakeClock())
    rt.on_pose(pose(0.0))
    plan = rt.on_scan(scan(0.0))
    assert plan is not None and plan.status == "holding"
    cmd, _ = rt.on_pose(pose(0.01))
    assert not moving(cmd)
    assert rt.status(Counter()).state == "waiting"


def test_pose_without_any_scan_does_not_move(rt):
    for i in range(10):
        cmd, _ = rt.on_pose(pose(i * 0.01))
        assert not moving(cmd)


def test_stale_scan_stops_the_robot(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    end = rt.params.certified_horizon
    cmd, _ = rt.on_pose(pose(end - 0.03))
    assert moving(cmd)
    cmd, _ = rt.on_pose(pose(end + 0.001))
    assert not moving(cmd)
    assert rt.status(Counter()).state == "stale"


def test_past_the_period_the_robot_brakes_to_a_stop_by_the_certificate_end(rt):
    """Without a new plan the speed follows |v| <= a_max (t_end - latency - t - dt_pose): full
    speed through the planning period, then a stop at a_max that ends a latency allowance
    before the certificate does (brute force: every pose at 100 Hz against the ramp)."""
    p = rt.params
    dt = 0.01
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    t_end = p.certified_horizon
    speeds = []
    for i in range(1, 60):
        t = i * dt
        cmd, _ = rt.on_pose(pose(t))
        speeds.append((t, abs(cmd.v)))
        assert abs(cmd.v) <= max(0.0, p.a_max * (t_end - p.latency_s - t - dt)) + 1e-12
        # the command holds until the next pose: a drive at a_max reaches it by then
        if t < p.horizon - p.latency_s:
            assert cmd.v > 0.0  # no braking during the planning period
    moving_until = max(t for t, v in speeds if v > 0.0)
    assert moving_until < t_end and moving_until > p.horizon
    # consecutive commands never ask for more than a_max
    for (t0, v0), (t1, v1) in itertools.pairwise(speeds):
        assert v0 - v1 <= p.a_max * (t1 - t0) + 1e-9


def test_out_of_order_pose_is_counted_and_answered_with_a_stop(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    rt.on_pose(pose(0.05))
    cmd, _ = rt.on_pose(pose(0.02, x=5.0))  # older than the newest: refused
    assert not moving(cmd)
    assert rt.rejected["pose/out_of_order"] == 1
    cmd, _ = rt.on_pose(pose(0.06))  # the stream goes on: nothing else was lost
    assert moving(cmd)


def test_invalid_scan_is_counted_holds_and_the_next_valid_scan_plans_again(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    assert moving(rt.on_pose(pose(0.01))[0])
    bad = np.full(BEAMS, np.nan)
    rt.on_pose(pose(0.2))
    plan = rt.on_scan(scan(0.2, bad))
    assert plan is not None and plan.status == "holding"
    assert rt.rejected["scan/invalid_scan"] == 1
    assert not moving(rt.on_pose(pose(0.21))[0])
    rt.on_scan(scan(0.4))
    rt.on_pose(pose(0.4))
    assert moving(rt.on_pose(pose(0.41))[0])


def test_scan_waits_for_the_pose_at_its_stamp_then_plans(rt):
    rt.on_pose(pose(0.0))
    assert rt.on_scan(scan(0.05)) is None  # pose at 0.05 not there yet
    _, plan = rt.on_pose(pose(0.06))
    assert plan is not None and plan.stamp == 0.05
    assert plan.pose_x == 0.0


def test_scan_without_pose_near_its_stamp_is_counted(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(1.5))
    rt.on_pose(pose(2.0))  # the bracket around 1.5 is 2 s wide: no trustworthy pose
    assert rt.rejected["scan/no_pose_at_stamp"] == 1


def test_a_scan_stamped_far_ahead_of_every_pose_is_refused_and_freezes_nothing(rt):
    rt.on_pose(pose(0.0))
    assert rt.on_scan(scan(1e6)) is None  # a corrupt or forged clock
    assert rt.rejected["scan/stamp_jump"] == 1
    rt.on_pose(pose(0.2))
    plan = rt.on_scan(scan(0.2))  # the real stream goes on
    assert plan is not None and plan.status in ("ok", "latched")
    assert moving(rt.on_pose(pose(0.21))[0])


def test_estop_stops_and_release_resumes_after_a_new_plan(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    rt.on_estop("estop_all", EStop(stamp=0.0, engaged=True))
    assert not moving(rt.on_pose(pose(0.01))[0])
    rt.on_pose(pose(0.2))
    assert rt.on_scan(scan(0.2)).status == "holding"
    assert not moving(rt.on_pose(pose(0.21))[0])
    rt.on_estop("estop_all", EStop(stamp=0.3, engaged=False))
    rt.on_scan(scan(0.4))
    rt.on_pose(pose(0.4))
    assert moving(rt.on_pose(pose(0.41))[0])


def test_one_robot_estop_scope_is_independent_of_the_fleet_one(rt):
    rt.on_estop("estop", EStop(stamp=0.0, engaged=True))
    rt.on_estop("estop_all", EStop(stamp=0.0, engaged=False))
    assert rt.estopped


def test_watchdog_stops_when_input_stops_arriving(rt):
    clock: FakeClock = rt._clock  # the injected clock
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    assert moving(rt.on_pose(pose(0.01))[0])
    assert rt.watchdog() is None
    clock.now += rt.params.pose_timeout_s + 0.01
    stop = rt.watchdog()
    assert stop is not None and not moving(stop) and stop.answers_stamp is None
    assert rt.watchdog() is None  # said once, not repeated while already stopped


def test_goal_message_replaces_the_goal(rt):
    rt.on_goal(Goal(stamp=1.0, x=-1.0, y=-1.0, tolerance=0.1))
    assert rt.goal == (-1.0, -1.0)
    assert rt.status(Counter()).goal_x == -1.0


def test_rejected_counts_merge_wire_and_runtime_reasons(rt):
    rt.on_pose(pose(1.0))
    rt.on_pose(pose(0.5))
    status = rt.status(Counter({"scan/malformed": 3}))
    assert status.rejected == {"pose/out_of_order": 1, "scan/malformed": 3}


# -- faults at the edges: what the agent does with what the wire makes of its input --------

def test_a_scan_not_newer_than_the_last_is_dropped_unanswered_and_keeps_the_plan(rt):
    rt.on_pose(pose(0.0))
    rt.on_pose(pose(0.2))
    newer = rt.on_scan(scan(0.2))
    assert newer is not None and newer.status in ("ok", "latched")
    assert rt.on_scan(scan(0.2)) is None  # duplicate
    assert rt.on_scan(scan(0.0)) is None  # overtaken on the wire
    assert rt.rejected["scan/out_of_order"] == 2
    cmd, _ = rt.on_pose(pose(0.21))
    assert moving(cmd)  # still on the newer plan


def test_a_scan_whose_pose_never_comes_is_answered_holding(rt):
    rt.on_pose(pose(0.0))
    assert rt.on_scan(scan(0.1)) is None  # its pose is on its way
    _, answer = rt.on_pose(pose(1.0))  # a pose dropout: nothing within pose_timeout_s
    assert answer is not None and answer.stamp == 0.1 and answer.status == "holding"
    assert rt.rejected["scan/no_pose_at_stamp"] == 1
    cmd, _ = rt.on_pose(pose(1.01))
    assert not moving(cmd)


def test_a_mocap_glitch_is_refused_with_a_stop_and_settles_a_waiting_scan(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    cmd, _ = rt.on_pose(pose(0.05, x=0.01))
    assert moving(cmd)
    assert rt.on_scan(scan(0.1)) is None  # waits for the pose at 0.1
    cmd, answer = rt.on_pose(pose(0.1, x=1.2))  # labels swapped / marker jump: 1.2 m in 50 ms
    assert not moving(cmd) and cmd.answers_stamp == 0.1
    assert answer is not None and answer.stamp == 0.1 and answer.status == "holding"
    assert rt.rejected["pose/implausible_jump"] == 1
    # the true pose again: accepted (the history never took the glitch)
    rt.on_pose(pose(0.15, x=0.02))
    assert rt.poses.newest()[0] == pytest.approx(0.02)


def test_a_jump_that_persists_is_the_robots_real_place_and_it_replans_from_there(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    stamps = np.arange(0.05, 0.5, 0.05)
    cmds = [rt.on_pose(pose(float(t), x=2.0))[0] for t in stamps]
    assert not any(moving(c) for c in cmds)  # never moves while it does not know
    assert rt.rejected["pose/relocalised"] == 1
    assert rt.poses.newest()[0] == 2.0
    last = float(stamps[-1])
    plan = rt.on_scan(scan(last))
    assert plan is not None and plan.pose_x == pytest.approx(2.0)
    cmd, _ = rt.on_pose(pose(last + 0.01, x=2.0))
    assert moving(cmd)


def test_a_latched_goal_delivered_again_changes_nothing(rt):
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    before = rt.navigator.waypoint_world
    rt.on_goal(Goal(stamp=0.0, x=2.0, y=0.5, tolerance=rt.goal_tolerance))
    assert rt.navigator.waypoint_world is before or np.array_equal(
        rt.navigator.waypoint_world, before)
    cmd, _ = rt.on_pose(pose(0.01))
    assert moving(cmd)


def test_deferred_plan_info_is_the_one_on_pose_would_have_built():
    """The agent publishes the command before it builds the PlanInfo: the same command and
    the same PlanInfo (seq, waypoint, arrays) as building it inside on_pose, plan by plan."""
    eager = AgentRuntime("r1", NavigatorParams(), FakeClock(), goal=(2.0, 0.5))
    lazy = AgentRuntime("r1", NavigatorParams(), FakeClock(), goal=(2.0, 0.5))
    rng = np.random.default_rng(3)
    built = 0
    for k in range(60):
        stamp = round(0.01 * k, 6)
        if k % 20 == 0:
            ranges = rng.uniform(0.5, 6.0, BEAMS)
            assert eager.on_scan(scan(stamp, ranges)) is None  # waits for its pose
            assert lazy.on_scan(scan(stamp, ranges)) is None
        p = pose(stamp, x=0.002 * k, yaw=0.1)
        cmd_e, info_e = eager.on_pose(p)
        cmd_l, pending = lazy.on_pose_deferred(p)
        assert cmd_e == cmd_l
        assert (info_e is None) == (pending is None)
        if pending is not None:
            info_l = pending()
            built += 1
            assert info_l.model_dump(exclude={"directions", "D"}) == info_e.model_dump(
                exclude={"directions", "D"})
            assert info_l.directions.tobytes() == info_e.directions.tobytes()
            assert info_l.D.tobytes() == info_e.D.tobytes()
    assert built == 3


# -- plan_stamp: which scan's plan a command executes (sim_world times scans end to end) ----

def test_commands_carry_the_stamp_of_the_scan_whose_plan_they_execute(rt):
    assert rt.on_pose(pose(0.0))[0].plan_stamp is None  # no plan yet
    rt.on_scan(scan(0.0))
    cmd, _ = rt.on_pose(pose(0.01))
    assert moving(cmd) and cmd.plan_stamp == 0.0
    assert rt.on_pose(pose(0.02))[0].plan_stamp == 0.0  # still that plan
    assert rt.on_scan(scan(0.2)) is None  # waits for the pose at 0.2
    cmd, plan = rt.on_pose(pose(0.2))  # the pose completes the scan: the new plan at once
    assert plan is not None and plan.stamp == 0.2
    assert moving(cmd) and cmd.plan_stamp == 0.2


def test_commands_on_a_plan_carry_the_end_of_its_certificate(rt):
    """stop_by = the plan's scan stamp + the certified horizon T' (the receiver stands by
    then, however late this command arrives); commands on no plan carry none."""
    horizon = rt.params.certified_horizon
    assert rt.on_pose(pose(0.0))[0].stop_by is None  # no plan yet
    rt.on_scan(scan(0.0))
    for t in (0.01, 0.1, 0.19):
        cmd, _ = rt.on_pose(pose(t))
        assert moving(cmd) and cmd.stop_by == 0.0 + horizon
    rt.on_scan(scan(0.2))
    cmd, _ = rt.on_pose(pose(0.2))
    assert cmd.stop_by == 0.2 + horizon
    late, _ = rt.on_pose(pose(0.2 + horizon + 0.01))  # past the certificate: a stop
    assert not moving(late) and late.stop_by is None


def test_a_planner_hold_is_a_plan_of_its_scan(rt):
    rt.on_pose(pose(0.0))
    plan = rt.on_scan(scan(0.0, np.full(BEAMS, 0.17)))  # walled in: no free disc
    assert plan is not None and plan.status == "holding"
    cmd, _ = rt.on_pose(pose(0.01))
    assert not moving(cmd) and cmd.plan_stamp == 0.0


@pytest.mark.parametrize("cause", ["no_goal", "invalid_scan", "no_pose", "estop", "stale"])
def test_stops_and_holds_execute_no_plan(cause):
    rt = AgentRuntime("r1", NavigatorParams(), FakeClock(),
                      goal=None if cause == "no_goal" else (2.0, 0.5))
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    if cause != "no_goal":
        assert rt.on_pose(pose(0.01))[0].plan_stamp == 0.0
    if cause == "invalid_scan":
        rt.on_pose(pose(0.2))
        rt.on_scan(scan(0.2, np.full(BEAMS, np.nan)))
        after = pose(0.21)
    elif cause == "no_pose":
        rt.on_scan(scan(0.1))
        rt.on_pose(pose(1.0))  # no pose near 0.1: answered holding, the plan dropped
        after = pose(1.01)
    elif cause == "estop":
        rt.on_estop("estop_all", EStop(stamp=0.0, engaged=True))
        assert rt.on_pose(pose(0.02))[0].plan_stamp is None
        rt.on_estop("estop_all", EStop(stamp=0.0, engaged=False))
        after = pose(0.03)  # released, but the plan was dropped with the e-stop
    elif cause == "stale":
        after = pose(rt.params.certified_horizon + 0.01)
    else:
        after = pose(0.01)
    cmd, _ = rt.on_pose(after)
    assert not moving(cmd) and cmd.plan_stamp is None


def test_the_watchdog_stop_executes_no_plan(rt):
    clock: FakeClock = rt._clock
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    assert rt.on_pose(pose(0.01))[0].plan_stamp == 0.0
    clock.now += rt.params.pose_timeout_s + 0.01
    stop = rt.watchdog()
    assert stop is not None and stop.plan_stamp is None


def test_a_robot_outside_its_disc_at_adoption_is_counted(rt):
    """The contract's adoption check, on the agent: a pose far off the plan's pose (more than
    the margin outside the disc) is counted, a pose at the plan's pose is not."""
    rt.on_pose(pose(0.0))
    rt.on_scan(scan(0.0))
    rt.on_pose(pose(0.01))  # at the scan pose: inside
    assert rt.status(Counter()).outside_disc_at_adoption == 0
    rt.on_pose(pose(0.19))
    rt.on_scan(scan(0.19))
    w = rt.navigator.waypoint_world
    r0 = rt.navigator.radius
    # directly away from W, just beyond R0 + margin (within the pose-jump bound)
    far = -(r0 + rt.params.margin + 0.01)
    rt.on_pose(pose(0.2, x=float(w[0]) + far))
    assert rt.status(Counter()).outside_disc_at_adoption == 1
