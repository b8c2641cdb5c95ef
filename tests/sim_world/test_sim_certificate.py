"""Acceleration limits in the world and the uncertified-motion clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_world.errors import WorldConfigError
from sim_world.geometry import make_static_map
from sim_world.lidar.spec import LidarSpec
from sim_world.monitor.certificate import CertificateMonitor
from sim_world.world import BodySpec, World

HZ = 64.0  # binary-exact dt
SMAP = make_static_map((-4, -4, 4, 4), True, [], [])
LIDAR = LidarSpec(beams=36, range_min=0.12, range_max=8.0)


def _world(a_max: float, certificate: CertificateMonitor | None = None) -> World:
    body = BodySpec("r1", "robot", 0.105, (-2.0, 0.0, 0.0), v_max=0.22, w_max=2.84,
                    a_max=a_max)
    return World(SMAP, [body], LIDAR, HZ, 5.0, 10.0, np.random.default_rng(1), "t", 1,
                 certificate=certificate)


def test_speed_changes_at_most_a_max_per_second_and_braking_distance_is_v2_over_2a():
    a_max = 2.5
    w = _world(a_max)
    w.set_command("r1", 0.22, 0.0)
    speeds = []
    for _ in range(20):
        w.step()
        speeds.append(float(w.snapshot().speeds[0]))
    # brute force: the speed ramps by a_max/HZ a step until it reaches the command
    expected = [min(0.22, a_max * (k + 1) / HZ) for k in range(20)]
    assert speeds == pytest.approx(expected, abs=1e-12)
    x_before = float(w.snapshot().poses[0, 0])
    w.set_command("r1", 0.0, 0.0)
    for _ in range(20):
        w.step()
    assert w.snapshot().speeds[0] == 0.0
    travelled = float(w.snapshot().poses[0, 0]) - x_before
    # discrete braking: sum of (v - k a dt) dt, within one step of v^2 / (2 a)
    assert travelled == pytest.approx(0.22 ** 2 / (2 * a_max), abs=0.22 / HZ)
    assert travelled > 0.0


def test_no_limit_follows_the_command_to_the_bit():
    w = _world(math.inf)
    w.set_command("r1", 0.17, 0.3)
    w.step()
    assert w.snapshot().speeds[0] == 0.17


def test_bad_a_max_is_refused():
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(WorldConfigError):
            BodySpec("r1", "robot", 0.1, (0.0, 0.0, 0.0), 0.2, 1.0, a_max=bad)
    with pytest.raises(WorldConfigError):
        CertificateMonitor(0.0)


def test_motion_past_the_certificate_is_counted_and_certified_motion_is_not():
    mon = CertificateMonitor(0.3)
    w = _world(math.inf, mon)
    w.set_command("r1", 0.2, 0.0)
    w.on_plan("r1", _Plan(stamp=0.0, radius=0.5))  # certifies [0, 0.3]
    for _ in range(64):  # one second of driving
        w.step()
    got = mon.summary()["uncertified_motion_s_per_robot"]["r1"]
    # steps ending after 0.3 s are uncertified: t in (0.3, 1.0], brute-force count of steps
    expected = sum(1 for k in range(1, 65) if k / HZ > 0.3) / HZ
    assert got == pytest.approx(expected, abs=1e-9)
    # a holding plan certifies nothing new; a plan does, from its stamp
    w.on_plan("r1", _Plan(stamp=1.0, radius=0.0))
    w.step()
    assert mon.summary()["uncertified_motion_s"] == pytest.approx(expected + 1 / HZ)
    w.on_plan("r1", _Plan(stamp=1.0, radius=0.4))
    w.step()
    assert mon.summary()["uncertified_motion_s"] == pytest.approx(expected + 1 / HZ)
    # an escape's motion is counted apart, as escape motion
    w.on_plan("r1", _Plan(stamp=1.5, radius=0.3, status="escape"))  # escapes to 1.8 s
    step_ends = []
    for _ in range(64):
        w.step()
        step_ends.append(w.t)
    summary = mon.summary()
    # brute force: steps ending within (1.3, 1.8] are escape, after 1.8 s uncertified
    assert summary["escape_motion_s"] == pytest.approx(
        sum(1 for t in step_ends if 1.3 < t <= 1.8) / HZ)
    expected += sum(1 for t in step_ends if t > 1.8) / HZ
    assert summary["uncertified_motion_s"] == pytest.approx(expected + 1 / HZ)
    # standing still is never uncertified
    w.set_command("r1", 0.0, 0.0)
    for _ in range(100):
        w.step()
    assert mon.summary()["uncertified_motion_s"] == pytest.approx(expected + 1 / HZ)
    assert w.report({}, {})["uncertified_motion_s"] == pytest.approx(expected + 1 / HZ)


class _Plan:
    def __init__(self, stamp: float, radius: float, status: str = "ok") -> None:
        self.stamp, self.radius, self.seq, self.status = stamp, radius, 0, status
        self.waypoint_x = self.waypoint_y = 0.0


# -- a command's stop_by: the receiver enforces the end of the certificate -----------------

@pytest.mark.parametrize("a_max", [2.5, 1.0, math.inf])
def test_a_command_never_drives_the_robot_past_its_stop_by(a_max: float):
    """Brute force over the steps: the speed never changes by more than a_max dt, and every
    step that ends after stop_by has the robot standing (no forward speed, no turning),
    although the command asks for full speed the whole time."""
    mon = CertificateMonitor(0.4)
    w = _world(a_max, mon)
    stop_by = 0.4
    w.on_plan("r1", _Plan(stamp=0.0, radius=0.5))  # certifies [0, 0.4]
    w.set_command("r1", 0.22, 1.0, stop_by=stop_by)
    previous, ends = 0.0, []
    for _ in range(64):
        w.step()
        snap = w.snapshot()
        speed, omega = float(snap.speeds[0]), float(snap.omegas[0])
        if math.isfinite(a_max):
            assert abs(speed - previous) <= a_max / HZ + 1e-12
        if w.t > stop_by - 1e-12:
            assert speed == 0.0 and omega == 0.0
            ends.append(w.t)
        previous = speed
    assert ends and mon.summary()["uncertified_motion_s"] == 0.0
    # it did drive while certified: the ramp holds back only what braking needs. Brute
    # force: the distance of the fastest profile that can stand at stop_by, speed
    # min(v_max, a t, a (stop_by - t)), within three steps at v_max
    ts = np.linspace(0.0, stop_by, 40001)
    ramp = np.minimum(ts, stop_by - ts)
    reach = np.full_like(ts, 0.22) if math.isinf(a_max) else a_max * ramp
    ideal = float(np.mean(np.minimum(0.22, reach)) * stop_by)
    driven = math.hypot(*(w.snapshot().poses[0, :2] - np.array([-2.0, 0.0])))
    assert ideal - 3 * 0.22 / HZ <= driven <= ideal


def test_without_stop_by_the_same_command_drives_on():
    """The same run without stop_by moves past 0.4 s (the test above can fail)."""
    mon = CertificateMonitor(0.4)
    w = _world(2.5, mon)
    w.on_plan("r1", _Plan(stamp=0.0, radius=0.5))
    w.set_command("r1", 0.22, 1.0)
    for _ in range(64):
        w.step()
    assert mon.summary()["uncertified_motion_s"] > 0.5


def test_a_fresh_stop_by_releases_the_robot():
    w = _world(2.5)
    w.set_command("r1", 0.2, 0.0, stop_by=0.0)  # already expired: stands
    w.step()
    assert w.snapshot().speeds[0] == 0.0
    w.set_command("r1", 0.2, 0.0, stop_by=5.0)
    w.step()
    assert w.snapshot().speeds[0] == pytest.approx(2.5 / HZ)
