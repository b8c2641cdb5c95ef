"""PoseBuffer: interpolation at scan stamps, refusal of stale or reordered poses."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.pose_buffer import PoseBuffer


def test_interpolates_position_linearly_between_samples():
    buf = PoseBuffer()
    buf.add(1.0, 0.0, 0.0, 0.0)
    buf.add(1.1, 1.0, 2.0, 0.0)
    np.testing.assert_allclose(buf.at(1.025, 0.25), [0.25, 0.5, 0.0], atol=1e-12)


def test_yaw_interpolates_on_the_short_arc_across_pi():
    buf = PoseBuffer()
    buf.add(0.0, 0.0, 0.0, math.pi - 0.1)
    buf.add(1.0, 0.0, 0.0, -math.pi + 0.1)
    yaw = buf.at(0.5, 1.0)[2]
    assert abs(abs(yaw) - math.pi) < 1e-9  # through pi, not through 0


def test_stamp_newer_than_newest_pose_waits():
    buf = PoseBuffer()
    buf.add(1.0, 0.0, 0.0, 0.0)
    assert buf.at(1.01, 0.25) is None


def test_out_of_order_and_repeated_poses_are_refused():
    buf = PoseBuffer()
    assert buf.add(1.0, 0.0, 0.0, 0.0)
    assert not buf.add(1.0, 5.0, 5.0, 0.0)
    assert not buf.add(0.5, 5.0, 5.0, 0.0)
    np.testing.assert_allclose(buf.newest(), [0.0, 0.0, 0.0])


def test_gap_too_large_gives_no_pose():
    buf = PoseBuffer()
    buf.add(0.0, 0.0, 0.0, 0.0)
    buf.add(2.0, 1.0, 0.0, 0.0)
    assert buf.at(1.0, 0.25) is None
    assert buf.at(0.05, 0.25) is None  # the bracket itself is too wide to trust


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=3, max_size=20), st.floats(0, 1))
def test_interpolation_matches_dense_linear_motion(xs, frac):
    """Poses sampled from a straight constant-speed motion interpolate back exactly."""
    buf = PoseBuffer()
    dt = 0.01
    for i, _ in enumerate(xs):
        buf.add(i * dt, 0.3 * i * dt, -0.2 * i * dt, 0.0)
    t = frac * (len(xs) - 1) * dt
    pose = buf.at(t, 0.25)
    np.testing.assert_allclose(pose[:2], [0.3 * t, -0.2 * t], atol=1e-9)
