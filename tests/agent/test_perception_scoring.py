"""Scoring helpers of the perception bench, against brute force."""

from __future__ import annotations

import math

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.perception.scoring import mode_coverage, truth_labels

T, MARGIN, VMAX = 0.25, 0.03, 1.5
vel = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)).map(np.array)


def brute_covered(kind: str, mode: str, est: np.ndarray, true: np.ndarray,
                  margin: float) -> bool:
    """Every sampled point of the true path over [0, T] within margin of the swept set
    (sampled too: that over-states distances by at most half a step, < 1 mm)."""
    taus = np.linspace(0.0, T, 201)
    path = taus[:, None] * true[None, :]
    if kind == "static":
        swept, rad = np.zeros((1, 2)), 0.0
    elif kind == "unconfirmed" or mode == "worst_case":
        swept, rad = np.zeros((1, 2)), VMAX * T
    elif mode == "exact":
        swept, rad = taus[:, None] * est[None, :], 0.0
    elif mode == "speed_only":
        swept, rad = np.zeros((1, 2)), float(np.hypot(*est)) * T
    else:
        u = est / max(float(np.hypot(*est)), 1e-12)
        swept, rad = taus[:, None] * (VMAX * u)[None, :], 0.0
    gap = np.hypot(path[:, None, 0] - swept[None, :, 0], path[:, None, 1] - swept[None, :, 1])
    return bool(np.all(gap.min(axis=1) <= rad + margin))


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(["moving", "unconfirmed", "static"]), vel, vel)
def test_coverage_matches_sampled_paths(kind: str, est: np.ndarray, true: np.ndarray) -> None:
    got = mode_coverage([(kind, est, true)], T, MARGIN, VMAX)
    for mode in ("exact", "speed_only", "direction_only", "worst_case"):
        if brute_covered(kind, mode, est, true, MARGIN - 2e-3):
            assert got[mode] == 1.0, mode
        if not brute_covered(kind, mode, est, true, MARGIN + 2e-3):
            assert got[mode] == 0.0, mode
    assert got["static (perception off)"] == float(np.hypot(*true) * T <= MARGIN)


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi), st.integers(0, 2**32 - 1))
def test_truth_labels_name_the_disc_each_beam_hit(yaw: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    angles = -math.pi + (2 * math.pi / 360) * np.arange(360)
    pose = np.array([0.3, -0.2, yaw])
    centres = np.array([[2.0, 0.5], [-1.5, 1.0], [0.5, -2.5], [0.3, -0.2]])  # last: the sensor
    radii = np.array([0.25, 0.105, 0.3, 0.105])
    walls = [(-4.0, -4.0, 4.0, -4.0), (4.0, -4.0, 4.0, 4.0), (4.0, 4.0, -4.0, 4.0),
             (-4.0, 4.0, -4.0, -4.0)]
    ranges = ray_cast(pose[:2], yaw, angles, [(*c, r) for c, r in zip(centres[:3], radii[:3],
                                                                       strict=True)],
                      walls, 8.0)
    ranges += rng.normal(0.0, 0.005, ranges.shape)
    labels = truth_labels(pose, ranges, angles, centres, radii, 0.03)
    for k in range(3):
        alone = ray_cast(pose[:2], yaw, angles, [(*centres[k], radii[k])], [], 8.0)
        with np.errstate(invalid="ignore"):
            hit = np.isfinite(alone) & (np.abs(alone - ranges) < 0.02)
        assert np.all(labels[hit] == k)
    walls_only = ray_cast(pose[:2], yaw, angles, [], walls, 8.0)
    assert np.all(labels[np.abs(walls_only - ranges) < 0.02] == -1)
    assert not np.any(labels == 3)
