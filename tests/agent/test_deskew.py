"""De-skewing a rotating LiDAR's scan (agent/deskew.py).

The wall test casts a real rotating scan in sim_world (beam b at its own instant) of a robot
turning at w_max 1 m from a straight wall, de-skews it with poses from a PoseBuffer fed by the
world's states, and checks the wall comes out straight and at the right place, and that it
does not without de-skewing, for a LiDAR spinning either way (clockwise: beam times against
the beam order, a negative time_increment). The cast itself is checked beam by beam against
the wall line hit from the robot's pose at that beam's own time. The transform is checked
against a per-point brute force, the beam times against their definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.deskew import beam_poses, beam_time_offsets, deskew_scan
from agent.errors import InvalidPoseError, InvalidScanError
from agent.params import NavigatorParams
from agent.pose_buffer import PoseBuffer
from agent.scan import ScanInput, measurement_points
from schemas.angles import wrap_angle
from sim_world.geometry import make_static_map
from sim_world.lidar.spec import LidarSpec
from sim_world.world import BodySpec, World

W_MAX = 2.84  # rad/s, TurtleBot3 Burger
V_MAX = 0.22  # m/s
WALL_X = 1.0  # m: the wall is the line x = 1, the robot starts at the origin


def _wall_scan(v: float, w: float, spin: str = "ccw"):
    """A robot at the origin, 1 m from the wall x = 1, driving (v, w) for 0.5 s; its
    rotating 360-beam scan at 5 Hz (LiDAR turning ``spin``), a PoseBuffer of its poses at
    every physics step and those poses (K, 4) [t, x, y, yaw] for an oracle of its own."""
    smap = make_static_map((-6, -6, 6, 6), False, [], [(WALL_X, -5.0, WALL_X, 5.0)])
    spec = LidarSpec(360, 0.16, 8.0, sweep_time=0.2, spin=spin)
    robot = BodySpec("r", "robot", 0.105, (0.0, 0.0, 0.3), V_MAX, W_MAX)
    world = World(smap, [robot], spec, 100.0, 5.0, 10.0, np.random.default_rng(0))
    buffer = PoseBuffer(capacity=100)
    track = [(world.t, *world.snapshot().poses[0])]
    world.set_command("r", v, w)
    for _ in range(50):
        world.step()
        track.append((world.t, *world.snapshot().poses[0]))
    for row in track:
        buffer.add(*row)
    return world.scans(["r"])[0].astype(np.float64), spec, world.t, buffer, np.array(track)


def _wall_range_at(track: np.ndarray, t: float, angle: float) -> float:
    """Brute force: the range along a beam at ``angle`` (rad, robot frame) from the robot's
    pose at time t (linear between the recorded steps, yaw unwrapped) to the wall x = 1."""
    yaw = np.unwrap(track[:, 3])
    x, y, heading = (float(np.interp(t, track[:, 0], col)) for col in (track[:, 1],
                                                                       track[:, 2], yaw))
    c = math.cos(heading + angle)
    if c <= 0.0:
        return math.inf
    r = (WALL_X - x) / c
    hit_y = y + r * math.sin(heading + angle)
    return r if abs(hit_y) <= 5.0 and r <= 8.0 else math.inf


def _wall_error(points: np.ndarray, stamp_pose: np.ndarray) -> tuple[float, float, float]:
    """(max distance m of the points from the true wall line, max residual m of the best line
    through them, distance m of that best line from the robot) for points (M, 2) in the scan
    frame at the stamp."""
    c, s = math.cos(stamp_pose[2]), math.sin(stamp_pose[2])
    world_x = stamp_pose[0] + c * points[:, 0] - s * points[:, 1]
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre)
    normal = vt[1]  # total least squares: the direction of least spread is the normal
    residual = np.abs((points - centre) @ normal)
    return float(np.abs(world_x - WALL_X).max()), float(residual.max()), abs(float(centre @ normal))


@pytest.mark.parametrize("spin", ["ccw", "cw"])
@pytest.mark.parametrize(("v", "w"), [(0.0, W_MAX), (V_MAX, W_MAX), (V_MAX, -W_MAX)])
def test_a_wall_seen_while_turning_at_w_max_is_straight_after_deskew(v: float, w: float,
                                                                      spin: str):
    ranges, spec, stamp, buffer, track = _wall_scan(v, w, spin)
    assert (spec.time_increment < 0.0) == (spin == "cw")
    # the scan is what each beam saw from where the robot was at that beam's own time
    sweep = spec.sweep_time
    for b, angle in enumerate(spec.angles()):
        age = (b if spin == "cw" else spec.beams - 1 - b) * sweep / spec.beams
        ref = _wall_range_at(track, stamp - age, float(angle))
        assert ranges[b] == ref or abs(ranges[b] - ref) <= 1e-5, (b, ranges[b], ref)
    offsets = beam_time_offsets(spec.beams, spec.time_increment)
    poses = beam_poses(lambda t: buffer.at(t, 0.05), stamp, offsets)
    stamp_pose = buffer.at(stamp, 0.05)
    assert poses is not None and stamp_pose is not None
    hit = np.isfinite(ranges)
    assert np.count_nonzero(hit) > 100  # the wall fills most of the front half
    deskewed = deskew_scan(ranges, spec.angles(), offsets, poses, stamp_pose)
    pts = deskewed.ranges[hit, None] * np.column_stack([np.cos(deskewed.angles[hit]),
                                                         np.sin(deskewed.angles[hit])])
    to_wall, straight, distance = _wall_error(pts, stamp_pose)
    assert to_wall <= 0.01 and straight <= 0.01
    assert distance == pytest.approx(WALL_X - stamp_pose[0], abs=0.01)
    assert np.all(np.isposinf(deskewed.ranges[~hit]))  # no return stays no return
    # as if every beam were measured at the stamp: not a straight wall at 1 m
    raw = ranges[hit, None] * np.column_stack([np.cos(spec.angles()[hit]),
                                               np.sin(spec.angles()[hit])])
    raw_to_wall, raw_straight, _ = _wall_error(raw, stamp_pose)
    assert raw_to_wall > 0.1 and raw_straight > 0.01


def test_deskewed_scan_feeds_the_planner_points_on_the_wall():
    ranges, spec, stamp, buffer, _ = _wall_scan(V_MAX, W_MAX)
    offsets = beam_time_offsets(spec.beams, spec.time_increment)
    poses = beam_poses(lambda t: buffer.at(t, 0.05), stamp, offsets)
    stamp_pose = buffer.at(stamp, 0.05)
    d = deskew_scan(ranges, spec.angles(), offsets, poses, stamp_pose)
    scan = ScanInput(ranges=d.ranges, angle_min=spec.angle_min,
                     angle_increment=spec.angle_increment, beam_angles=d.angles)
    params = NavigatorParams(range_min=0.16, range_max=8.0)
    ms = measurement_points(scan, params)
    finite = np.isfinite(d.ranges)
    pts = ms.points[finite]
    c, s = math.cos(stamp_pose[2]), math.sin(stamp_pose[2])
    assert np.abs(stamp_pose[0] + c * pts[:, 0] - s * pts[:, 1] - WALL_X).max() <= 0.01
    np.testing.assert_allclose(scan.basis()[:, 0], np.cos(d.angles), atol=1e-15)
    np.testing.assert_array_equal(scan.angles(), d.angles)


def test_bad_beam_angles_are_an_invalid_scan():
    scan = ScanInput(ranges=np.ones(4), angle_min=-math.pi, angle_increment=math.pi / 2,
                     beam_angles=np.array([0.0, 1.0, np.nan, 2.0]))
    with pytest.raises(InvalidScanError):
        measurement_points(scan, NavigatorParams())
    with pytest.raises(InvalidScanError):
        ScanInput(ranges=np.ones(4), angle_min=0.0, angle_increment=0.1,
                  beam_angles=np.zeros(3)).angles()


# -- the transform against brute force ------------------------------------------------------

readings = st.one_of(st.floats(0.0, 9.0), st.sampled_from([math.inf, -math.inf, math.nan, -1.0]))
coords = st.floats(-5.0, 5.0)
yaws = st.floats(-10.0, 10.0)


@st.composite
def skewed_scans(draw):
    n = draw(st.integers(1, 24))
    ranges = np.array(draw(st.lists(readings, min_size=n, max_size=n)))
    angles = np.array(draw(st.lists(st.floats(-4.0, 4.0), min_size=n, max_size=n)))
    offsets = np.array(draw(st.lists(st.floats(0.0, 0.3), min_size=n, max_size=n)))
    poses = np.array(draw(st.lists(st.tuples(coords, coords, yaws), min_size=n, max_size=n)))
    stamp_pose = np.array(draw(st.tuples(coords, coords, yaws)))
    return ranges, angles, offsets, poses, stamp_pose


def _same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2.0 * math.pi)) <= 1e-9


@settings(max_examples=200, deadline=None)
@given(scan=skewed_scans())
def test_deskew_is_the_rigid_transform_of_every_point(scan):
    ranges, angles, offsets, poses, stamp_pose = scan
    out = deskew_scan(ranges, angles, offsets, poses, stamp_pose)
    assert np.all((out.angles > -math.pi) & (out.angles <= math.pi))
    xs, ys, ts = stamp_pose
    for b in range(ranges.shape[0]):
        x, y, t = poses[b]
        r = ranges[b]
        if offsets[b] == 0.0:  # measured at the stamp: as it was
            assert out.ranges[b] == r or (math.isnan(r) and math.isnan(out.ranges[b]))
            assert _same_angle(out.angles[b], angles[b])
            continue
        if math.isfinite(r) and r >= 0.0:
            wx = x + r * math.cos(t + angles[b])  # the world point of the return
            wy = y + r * math.sin(t + angles[b])
            qx = math.cos(ts) * (wx - xs) + math.sin(ts) * (wy - ys)
            qy = -math.sin(ts) * (wx - xs) + math.cos(ts) * (wy - ys)
            got = out.ranges[b] * np.array([math.cos(out.angles[b]), math.sin(out.angles[b])])
            np.testing.assert_allclose(got, [qx, qy], atol=1e-9)
        else:  # specials keep their reading, on the beam turned into the stamp frame
            assert out.ranges[b] == r or (math.isnan(r) and math.isnan(out.ranges[b]))
            assert _same_angle(out.angles[b], angles[b] + t - ts)


@settings(max_examples=200, deadline=None)
@given(scan=skewed_scans())
def test_deskew_with_the_stamp_pose_at_every_beam_is_the_identity(scan):
    ranges, angles, offsets, _, stamp_pose = scan
    still = np.repeat(stamp_pose[None, :], ranges.shape[0], axis=0)
    out = deskew_scan(ranges, angles, offsets, still, stamp_pose)
    np.testing.assert_array_equal(out.ranges, ranges)
    np.testing.assert_array_equal(out.angles, wrap_angle(angles))


@settings(max_examples=100, deadline=None)
@given(beams=st.integers(1, 400), increment=st.floats(0.0, 0.01),
       x0=coords, y0=coords, yaw0=st.floats(-3.0, 3.0), vx=st.floats(-1, 1),
       vy=st.floats(-1, 1), w=st.floats(-3.0, 3.0))
def test_beam_poses_follow_the_pose_source(beams, increment, x0, y0, yaw0, vx, vy, w):
    stamp = 10.0
    offsets = beam_time_offsets(beams, increment)
    assert offsets[-1] == 0.0 and offsets.shape == (beams,)
    np.testing.assert_allclose(offsets, (beams - 1 - np.arange(beams)) * increment)

    def pose_at(t: float) -> np.ndarray:  # a straight drive at a constant turn rate
        return np.array([x0 + vx * t, y0 + vy * t, wrap_angle(yaw0 + w * t)])

    poses = beam_poses(pose_at, stamp, offsets)
    assert poses is not None
    for b in range(beams):
        ref = pose_at(stamp - offsets[b])
        np.testing.assert_allclose(poses[b, :2], ref[:2], atol=1e-9)
        assert _same_angle(poses[b, 2], ref[2])
    # a source without poses older than 0.055 s: None as soon as a beam is older
    short = beam_poses(lambda t: None if t < stamp - 0.055 else pose_at(t), stamp,
                       beam_time_offsets(beams, 0.01))
    assert (short is None) == (beams >= 7)


def test_bad_deskew_inputs_are_refused():
    ok = (np.ones(3), np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.zeros(3))
    deskew_scan(*ok)
    for i, bad in ((0, np.ones((3, 1))), (1, np.zeros(2)), (2, np.array([0.0, -1.0, 0.0])),
                   (1, np.array([0.0, np.nan, 0.0]))):
        args = list(ok)
        args[i] = bad
        with pytest.raises(InvalidScanError):
            deskew_scan(*args)
    with pytest.raises(InvalidPoseError):
        deskew_scan(*ok[:3], np.zeros((2, 3)), ok[4])
    with pytest.raises(InvalidPoseError):
        deskew_scan(*ok[:4], np.array([0.0, np.inf, 0.0]))
    with pytest.raises(InvalidScanError):
        beam_time_offsets(0, 0.001)
    for bad_increment in (math.nan, math.inf, -math.inf):
        with pytest.raises(InvalidScanError):
            beam_time_offsets(10, bad_increment)


@settings(max_examples=300, deadline=None)
@given(beams=st.integers(1, 4096), increment=st.floats(-1e-2, 1e-2))
def test_beam_time_offsets_are_their_definition_for_either_sign(beams: int, increment: float):
    """By definition: beam b at ``stamp - (B - 1 - b) ti`` for ti >= 0, at ``stamp - b |ti|``
    for ti < 0; the newest beam at the stamp, none after it."""
    offsets = beam_time_offsets(beams, increment)
    assert offsets.shape == (beams,) and offsets.dtype == np.float64
    for b in range(0, beams, max(1, beams // 97)):  # a spread of beams, and the two ends
        ref = (beams - 1 - b) * increment if increment >= 0.0 else b * abs(increment)
        assert offsets[b] == ref
    assert offsets[-1] == (0.0 if increment >= 0.0 else (beams - 1) * abs(increment))
    assert offsets[0] == ((beams - 1) * increment if increment >= 0.0 else 0.0)
    assert float(offsets.min()) == 0.0


@settings(max_examples=50, deadline=None)
@given(gap_start=st.floats(-3.0, 3.0), gap=st.floats(0.0, 1.0))
def test_unsensed_angles_cover_every_gap_wider_than_one_and_a_half_beams(gap_start, gap):
    """Brute force: remove a sector from a 360-beam ring; with the filled directions added
    every direction of the turn is within 0.75 increments of a beam or filled direction."""
    from agent.deskew import unsensed_angles

    inc = 2 * math.pi / 360
    ring = -math.pi + inc * np.arange(360)
    rel = np.mod(ring - gap_start, 2 * math.pi)
    kept = ring[~((rel > 0.0) & (rel < gap))]
    extra = unsensed_angles(kept, inc)
    every = np.concatenate([kept, extra])
    probe = np.linspace(-math.pi, math.pi, 2000, endpoint=False)
    diff = np.abs(np.angle(np.exp(1j * (probe[:, None] - every[None, :]))))
    assert diff.min(axis=1).max() <= 0.75 * inc + 1e-9
    # nothing is added where the beams are regular
    if kept.size == ring.size:
        assert extra.size == 0
