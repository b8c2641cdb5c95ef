"""The scan framer: unsensed sectors are filled from the previous scan, never left free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.scan import ScanInput
from agent.scan_frame import ScanFramer

N = 360
INC = 2 * math.pi / N
ANGLES = -math.pi + INC * np.arange(N)


def _ring(radius: float) -> np.ndarray:
    return np.full(N, radius)


def _turning(w: float):
    """Pose source of a robot at the origin turning at w rad/s, yaw 0 at t = 1 s."""
    return lambda t: np.array([0.0, 0.0, w * (t - 1.0)])


@pytest.mark.parametrize("ti", [0.2 / N, -0.2 / N])  # a LiDAR turning ccw, or cw
def test_turning_against_the_spin_leaves_a_sector_that_is_filled_not_free(ti: float):
    framer = ScanFramer(clearance_radius=0.16, range_max=8.0)
    w = -2.84 if ti > 0.0 else 2.84  # against the spin
    out = framer.deskewed(_ring(2.0), -math.pi, INC, ti, 1.0, _turning(w), np.zeros(3))
    assert out is not None
    ranges, angles, ages = out
    assert ages is not None  # de-skewed, whichever way the beam times run
    # brute force: beam b was measured at 1 - (N - 1 - b) ti (ti >= 0) or 1 - b |ti|
    b = np.arange(N)
    expected_age = (N - 1 - b) * ti if ti > 0.0 else b * -ti
    np.testing.assert_allclose(ages, expected_age, atol=1e-15)
    # the ring stays a ring, each return turned by w times its age
    np.testing.assert_allclose(ranges, 2.0)
    turned = np.angle(np.exp(1j * (angles - (ANGLES - w * expected_age))))
    assert np.abs(turned).max() <= 1e-9
    scan = framer.finish(ScanInput(ranges=ranges, angle_min=-math.pi, angle_increment=INC,
                                   beam_angles=angles), ages, np.zeros(3))
    # brute force: every direction of the turn is within 0.75 increments of some return
    probe = np.linspace(-math.pi, math.pi, 3000, endpoint=False)
    every = scan.angles()
    gap = np.abs(np.angle(np.exp(1j * (probe[:, None] - every[None, :])))).min(axis=1)
    assert gap.max() <= 0.75 * INC + 1e-9
    added = scan.ranges.shape[0] - N
    assert added >= int(0.5 / INC)  # 0.57 rad unsensed at 2.84 rad/s
    # no previous scan: filled just outside the clearance (no move goes there)
    assert np.allclose(scan.ranges[N:], 0.17)


def test_turning_with_the_spin_leaves_no_sector_unsensed():
    """A clockwise LiDAR (negative increment) on a robot turning clockwise: the beams overlap
    instead of leaving a gap, so nothing is added."""
    framer = ScanFramer(clearance_radius=0.16, range_max=8.0)
    r, a, ages = framer.deskewed(_ring(2.0), -math.pi, INC, -0.2 / N, 1.0, _turning(-2.84),
                                 np.zeros(3))
    assert ages is not None
    scan = framer.finish(ScanInput(ranges=r, angle_min=-math.pi, angle_increment=INC,
                                   beam_angles=a), ages, np.zeros(3))
    assert scan.ranges.shape[0] == N


def test_the_previous_scan_fills_the_sector_when_it_saw_it():
    framer = ScanFramer(clearance_radius=0.16, range_max=8.0)
    ti = 0.2 / N
    # an instant scan first: the ring at 2 m everywhere, remembered in the world frame
    first = ScanInput(ranges=_ring(2.0), angle_min=-math.pi, angle_increment=INC)
    framer.finish(first, None, np.zeros(3))
    out = framer.deskewed(_ring(2.0), -math.pi, INC, ti, 1.0, _turning(-2.84), np.zeros(3))
    ranges, angles, ages = out
    scan = framer.finish(ScanInput(ranges=ranges, angle_min=-math.pi, angle_increment=INC,
                                   beam_angles=angles), ages, np.zeros(3))
    assert scan.ranges.shape[0] > N
    assert np.allclose(scan.ranges[N:], 2.0)  # the ring, where the last scan saw it


def test_driving_past_a_close_body_opens_no_gap():
    """Translation moves the returns' bearings (parallax) but not the beams: nothing added."""
    framer = ScanFramer(clearance_radius=0.16, range_max=8.0)
    ti = 0.2 / N
    ranges = _ring(3.0)
    ranges[np.abs(ANGLES - 1.0) < 0.2] = 0.4  # a body close on the left
    drive = lambda t: np.array([0.22 * (t - 1.0), 0.0, 0.0])  # noqa: E731
    r, a, ages = framer.deskewed(ranges, -math.pi, INC, ti, 1.0, drive, np.zeros(3))
    scan = framer.finish(ScanInput(ranges=r, angle_min=-math.pi, angle_increment=INC,
                                   beam_angles=a), ages, np.zeros(3))
    assert scan.ranges.shape[0] == N
