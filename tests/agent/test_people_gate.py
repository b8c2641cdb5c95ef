"""Never into a person: the speed is dropped while it would drive towards someone in reach.

The rule against brute force (a small step along the heading: does the distance to the
person's centre shrink, for some velocity of theirs within two sigma?), the memory of who is
a person, and the navigator's commands with a person in and out of reach.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.lookahead import (
    PERSON_MEMORY_S,
    PERSON_MEMORY_SCANS,
    PERSON_SPEED_FACTOR,
    PeopleInReach,
    PeopleWatch,
    drives_towards,
)
from agent.navigator import Navigator
from agent.params import NavigatorParams
from agent.perception.pipeline import TrackSnapshot
from agent.runtime import AgentRuntime
from agent.scan import ScanInput
from schemas.messages import LaserScan, Pose2D

R_BODY = 0.105


def people_in_reach(tracks, stamp, v_max, horizon_s):
    """The people of one scan alone: a watch without memory."""
    return PeopleWatch(v_max, horizon_s, memory_s=0.0).update(tracks, stamp)


def _tracks(positions, velocities, confirmed=None, speed_std=0.1) -> TrackSnapshot:
    pos = np.array(positions, dtype=float).reshape(-1, 2)
    n = pos.shape[0]
    return TrackSnapshot(np.arange(n), pos, np.array(velocities, dtype=float).reshape(n, 2),
                         np.full(n, 0.25),
                         np.ones(n, bool) if confirmed is None else np.array(confirmed),
                         np.full(n, 10), np.full(n, speed_std))


#: the person's velocities brute force tries: the centre and 720 points on the doubt's circle
_AROUND = np.concatenate([[[0.0, 0.0]], np.stack([np.cos(a := np.linspace(0, 2 * math.pi, 720,
                                                                          endpoint=False)),
                                                  np.sin(a)], axis=1)])


def _brute_towards(pose, v, stamp, people: PeopleInReach, eps=1e-7) -> bool:
    """A step of eps seconds at v along the heading: closer to a person in reach, for some
    velocity of theirs within their doubt of the estimate (tried on a dense circle)?"""
    step = v * eps * np.array([math.cos(pose[2]), math.sin(pose[2])])
    for k in range(len(people)):
        centre = people.positions[k] + people.velocities[k] * max(stamp - people.stamp, 0.0)
        now = math.dist(pose[:2], centre)
        if now - people.radii[k] - R_BODY >= people.reach[k]:
            continue
        if math.dist(pose[:2] + step, centre) >= now - 1e-15:
            continue  # not towards their centre
        # closer to where they are a moment later, for one of their possible velocities
        later = centre + (people.velocities[k] + people.doubt[k] * _AROUND) * eps
        if np.any(np.hypot(*(pose[:2] + step - later).T) < now - 1e-15):
            return True
    return False


coord = st.floats(-2.0, 2.0, allow_nan=False)
vel = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(x=coord, y=coord, yaw=st.floats(-math.pi, math.pi),
       v=st.one_of(st.floats(-0.22, -1e-3), st.floats(1e-3, 0.22), st.just(0.0)),
       dt=st.floats(0.0, 0.4),
       people=st.lists(st.tuples(coord, coord, vel, vel), min_size=1, max_size=3),
       doubt=st.sampled_from([0.0, 0.1, 0.6]))
def test_towards_a_person_in_reach_matches_brute_force(x, y, yaw, v, dt, people, doubt):
    arr = np.array(people)
    tracks = _tracks(arr[:, :2], arr[:, 2:])
    near = people_in_reach(tracks, 1.0, 0.22, 0.35)
    assert not near.doubt.any()  # one scan alone: what they read as is believed
    near = replace(near, doubt=np.full(len(near), doubt))
    pose = np.array([x, y, yaw])
    # a heading (or a relative velocity) at right angles to a centre line is neither:
    # brute force cannot decide it
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    for k in range(len(near)):
        centre = near.positions[k] + near.velocities[k] * dt
        line = centre - pose[:2]
        dist = np.hypot(*line)
        scale = 1e-6 * (1 + dist)
        # and the circle's dense sampling misses a closing speed within 1e-4 m/s of zero
        worst = line @ (v * heading - near.velocities[k]) / max(dist, 1e-12) + doubt
        if abs(line @ heading) < scale or abs(worst) < (1e-4 if doubt else scale):
            return
    got = drives_towards(pose, v, 1.0 + dt, near, R_BODY)
    assert got == _brute_towards(pose, v, 1.0 + dt, near)


def test_only_confirmed_people_faster_than_robots_are_in_reach():
    """A robot of the fleet (at most v_max), an unconfirmed track and a track read as fast
    with a sigma that reaches down to v_max are not people; a person's reach is their speed
    plus two sigma over the horizon."""
    speed = PERSON_SPEED_FACTOR * 0.22
    tracks = _tracks([[1, 0], [0, 1], [2, 2]], [[0.22, 0], [speed + 0.5, 0], [1.0, 0]],
                     confirmed=[True, True, False], speed_std=0.2)
    near = people_in_reach(tracks, 3.0, 0.22, 0.35)
    assert len(near) == 1 and np.allclose(near.positions, [[0, 1]])
    assert math.isclose(near.reach[0], (speed + 0.5 + 2 * 0.2) * 0.35)
    assert near.stamp == 3.0
    noisy = _tracks([[0, 1]], [[0.4, 0]], speed_std=0.4)  # 0.4 - 0.4 m/s: maybe a robot
    assert len(people_in_reach(noisy, 3.0, 0.22, 0.35)) == 0


def test_a_person_stays_one_while_their_velocity_lags_a_turn():
    """A walker read at 0.62 m/s in PERSON_MEMORY_SCANS scans, then, turning round, at 0.36
    m/s (under the person test): still a person within PERSON_MEMORY_S of the last reading
    as one, with the reach of the faster speed; not after it, not once the track is
    unconfirmed or gone, and not after fewer readings as a person (robots read as fast on
    noise for up to 21 scans in the doorway)."""
    fast = _tracks([[0, 1]], [[0, 0.62]], speed_std=0.1)
    slow = _tracks([[0, 1.1]], [[0, 0.36]], speed_std=0.28)
    assert len(people_in_reach(slow, 0.2, 0.22, 0.35)) == 0  # one scan alone: not a person

    def walked(watch: PeopleWatch, t0: float, scans: int = PERSON_MEMORY_SCANS) -> float:
        for k in range(scans):
            assert len(watch.update(fast, t0 + 0.2 * k)) == 1
        return t0 + 0.2 * (scans - 1)

    watch = PeopleWatch(0.22, 0.35)
    last = walked(watch, 0.0)
    assert not watch.update(fast, last).doubt.any()
    near = watch.update(slow, last + 0.2)
    assert len(near) == 1 and math.isclose(near.reach[0], (0.62 + 2 * 0.28) * 0.35)
    assert near.doubt[0] == 2 * 0.28 and np.allclose(near.velocities, [[0, 0.36]])
    assert len(watch.update(slow, last + PERSON_MEMORY_S)) == 1
    assert len(watch.update(slow, last + PERSON_MEMORY_S + 0.01)) == 0
    assert len(watch.update(slow, last + PERSON_MEMORY_S + 0.02)) == 0  # forgotten for good
    last = walked(watch, 5.0)
    assert len(watch.update(_tracks([[0, 1]], [[0, 0.36]], confirmed=[False]), last + 0.2)) == 0
    last = walked(watch, 8.0)
    other = TrackSnapshot(np.array([7]), np.array([[0.0, 1.0]]), np.array([[0.0, 0.36]]),
                          np.full(1, 0.25), np.ones(1, bool), np.full(1, 10), np.full(1, 0.28))
    assert len(watch.update(other, last + 0.2)) == 0  # a new id (track 0 died): not remembered
    brief = PeopleWatch(0.22, 0.35)
    last = walked(brief, 0.0, PERSON_MEMORY_SCANS - 1)
    assert len(brief.update(slow, last + 0.2)) == 0


def test_moving_after_a_walker_whose_velocity_is_in_doubt_is_stopped():
    """A walker 0.15 m ahead, read as a person walking away at 0.6 m/s, then as slower
    (0.36 m/s, sigma 0.2: they may be turning round): driving after them at 0.2 m/s is
    allowed while they read as a person, and stopped once their velocity is in doubt, since
    it may be off by two sigma (0.4 m/s) and the two may be closing; backing away is not."""
    pose = np.array([0.0, 0.0, 0.0])
    ahead = [[0.15 + 0.25 + R_BODY, 0]]
    watch = PeopleWatch(0.22, 0.35)
    for k in range(PERSON_MEMORY_SCANS):
        sure = watch.update(_tracks(ahead, [[0.6, 0]], speed_std=0.05), 0.2 * k)
    assert not drives_towards(pose, 0.2, 0.4, sure, R_BODY)
    doubted = watch.update(_tracks(ahead, [[0.36, 0]], speed_std=0.2), 0.6)
    assert drives_towards(pose, 0.2, 0.6, doubted, R_BODY)
    assert not drives_towards(pose, -0.2, 0.6, doubted, R_BODY)


def _open_scan(tracks: TrackSnapshot | None) -> ScanInput:
    n = 360
    return ScanInput(ranges=np.full(n, np.inf), angle_min=-math.pi,
                     angle_increment=2 * math.pi / n, tracks=tracks)


def test_the_navigator_stands_and_turns_rather_than_drive_into_a_person():
    """Open space, the goal 3 m ahead, a person walking across 0.3 m ahead of the body: the
    plan is a move ahead, and the command keeps its turn but drops its speed; the same
    person behind the robot, or out of reach, leaves the command as it is."""
    p = NavigatorParams()
    pose = np.array([0.0, 0.0, 0.0])

    def command(person_xy, with_stamp=True):
        nav = Navigator(p)
        nav.set_goal(np.array([3.0, 0.0]))
        tracks = _tracks([person_xy], [[0.0, 1.0]])
        nav.on_scan(_open_scan(tracks), pose, 0.0)
        return nav.on_pose(pose, 0.05 if with_stamp else None), nav.stops_towards_people

    (v_free, w_free), _ = command((0.3 + 0.25 + R_BODY, 0.0), with_stamp=False)
    assert v_free > 0.0
    (v, w), stops = command((0.3 + 0.25 + R_BODY, 0.0))
    assert v == 0.0 and w == w_free and stops == 1
    (v_behind, w_behind), stops = command((-(0.3 + 0.25 + R_BODY), 0.0))
    assert (v_behind, w_behind) == (v_free, w_free) and stops == 0
    (v_far, _), stops = command((3.0, 0.0))  # 2.6 m away: 1.2 m/s closes 0.5 m in 0.35 s
    assert v_far == v_free and stops == 0


def test_the_agent_status_counts_the_stops_towards_people():
    """Through the runtime: a plan made with a person 0.3 m ahead, then a pose; the command
    drives nowhere and AgentStatus reports one stop (none before)."""
    rt = AgentRuntime("r1", NavigatorParams(), lambda: 100.0, goal=(3.0, 0.0))
    rt.on_pose(Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0))
    n = 360
    rt.on_scan(LaserScan(stamp=0.0, angle_min=-math.pi, angle_max=math.pi - 2 * math.pi / n,
                         angle_increment=2 * math.pi / n, time_increment=0.0, scan_time=0.2,
                         range_min=0.16, range_max=8.0,
                         ranges=np.full(n, 3.0, dtype=np.float32)))
    assert rt.status(Counter()).stops_towards_people == 0
    # the same plan, with the person the runtime's tracker would confirm after a few scans
    tracks = _tracks([(0.3 + 0.25 + R_BODY, 0.0)], [[0.0, 1.0]])
    rt.navigator.on_scan(_open_scan(tracks), np.zeros(3), 0.0)
    cmd, _ = rt.on_pose(Pose2D(stamp=0.05, x=0.0, y=0.0, yaw=0.0))
    assert cmd.v == 0.0
    assert rt.status(Counter()).stops_towards_people == 1
