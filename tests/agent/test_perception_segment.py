"""Segmentation: clusters vs a plain-loop reference, special beams, walls, occlusion flags."""

from __future__ import annotations

import math

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.perception.params import PerceptionParams
from agent.perception.segment import body_candidates, clusters, is_full_turn
from agent.perception.walls import structure_mask

P = PerceptionParams()
B = 360
ANGLES = -math.pi + (2 * math.pi / B) * np.arange(B)
RMIN, RMAX = 0.16, 8.0
WALLS = [(-4.0, -4.0, 4.0, -4.0), (4.0, -4.0, 4.0, 4.0), (4.0, 4.0, -4.0, 4.0),
         (-4.0, 4.0, -4.0, -4.0)]


def reference_partition(ranges: np.ndarray, angles: np.ndarray, full: bool) -> list[set[int]]:
    """Clusters by walking the beams one at a time (the rule written out plainly)."""
    lam = math.radians(P.break_lambda_deg)
    n = len(ranges)

    def good(i: int) -> bool:
        r = float(ranges[i])
        return math.isfinite(r) and RMIN <= r <= RMAX

    def linked(i: int, j: int) -> bool:
        if not (good(i) and good(j)):
            return False
        dphi = abs(math.remainder(float(angles[j] - angles[i]), 2 * math.pi))
        rho = min(float(ranges[i]), float(ranges[j]))
        adapt = rho * math.sin(dphi) / math.sin(lam - dphi) if lam - dphi > 1e-9 else 0.0
        thr = max(adapt + 3 * P.range_noise_std, P.break_min_m)
        return abs(float(ranges[j]) - float(ranges[i])) <= thr

    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    pairs = [(i, i + 1) for i in range(n - 1)] + ([(n - 1, 0)] if full and n > 2 else [])
    for i, j in pairs:
        if linked(i, j):
            parent[find(i)] = find(j)
    groups: dict[int, set[int]] = {}
    for i in range(n):
        if good(i):
            groups.setdefault(find(i), set()).add(i)
    return sorted(groups.values(), key=min)


special = st.sampled_from([math.nan, math.inf, -math.inf, 0.05, 9.5])
beam = st.one_of(st.floats(0.2, 7.5), special)


@settings(max_examples=150, deadline=None)
@given(st.lists(beam, min_size=3, max_size=60), st.booleans())
def test_clusters_match_plain_reference(values: list[float], full: bool) -> None:
    ranges = np.array(values)
    n = len(values)
    span = 2 * math.pi if full else math.radians(120)
    angles = -math.pi + (span / n if full else span / (n - 1)) * np.arange(n)
    assert is_full_turn(angles) == full
    runs, good, _, is_full = clusters(ranges, angles, RMIN, RMAX, P)
    assert is_full == full
    got = sorted((set(b.tolist()) for b in runs.split()), key=min)
    assert got == reference_partition(ranges, angles, full)
    # every run is in scan order (across the seam on a full turn)
    for b in runs.split():
        assert np.all(np.diff(b) % n == 1)
    # no-return, too-close and NaN beams never join a cluster
    bad = ~np.isfinite(ranges) | (ranges < RMIN) | (ranges > RMAX)
    assert np.all(runs.labels(n)[bad] == -1)
    assert np.array_equal(good, ~bad)


def test_members_follow_the_seam() -> None:
    ranges = np.full(B, np.inf)
    ranges[[357, 358, 359, 0, 1, 2]] = 2.0  # a body straddling the seam at +-pi
    runs, _, _, _ = clusters(ranges, ANGLES, RMIN, RMAX, P)
    assert [b.tolist() for b in runs.split()] == [[357, 358, 359, 0, 1, 2]]


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-math.pi, math.pi))
def test_room_walls_are_structure(x: float, y: float, yaw: float) -> None:
    ranges = ray_cast(np.array([x, y]), yaw, ANGLES, [], WALLS, RMAX)
    runs, good, link, _ = clusters(ranges, ANGLES, RMIN, RMAX, P)
    with np.errstate(invalid="ignore"):  # inf * sin(0) on no-return beams, zeroed next
        pts = np.stack([ranges * np.cos(ANGLES), ranges * np.sin(ANGLES)], axis=1)
    pts[~good] = 0.0
    mask, _ = structure_mask(pts, good, runs, link, True, 2 * math.pi / B, P)
    assert mask[good].all()


@settings(max_examples=150, deadline=None)
@given(st.floats(0.4, 7.0), st.floats(-math.pi, math.pi), st.floats(0.05, 0.35),
       st.floats(0.0, 0.01), st.integers(0, 2**32 - 1))
def test_bodies_are_never_walls(dist: float, bearing: float, radius: float, noise: float,
                                seed: int) -> None:
    """A disc within the body prior, alone or in front of a wall, is never structure."""
    c = (dist * math.cos(bearing), dist * math.sin(bearing), radius)
    if dist - radius < 0.2 or not -4.0 + 0.1 < c[0] - radius < c[0] + radius < 8.0 - 0.1:
        return  # too close to the sensor, or touching / behind a wall
    rng = np.random.default_rng(seed)
    walls = [(-4.0, -8.0, -4.0, 8.0), (8.0, -8.0, 8.0, 8.0)]
    ranges = ray_cast(np.zeros(2), 0.0, ANGLES, [c], walls, RMAX)
    finite = np.isfinite(ranges)
    ranges[finite] += rng.normal(0.0, noise, int(finite.sum()))
    on_disc = ray_cast(np.zeros(2), 0.0, ANGLES, [c], [], RMAX)
    with np.errstate(invalid="ignore"):
        hits = np.isfinite(on_disc) & (np.abs(on_disc - ranges) < 0.05)
    runs, good, link, _ = clusters(ranges, ANGLES, RMIN, RMAX, P)
    with np.errstate(invalid="ignore"):  # inf * sin(0) on no-return beams, zeroed next
        pts = np.stack([ranges * np.cos(ANGLES), ranges * np.sin(ANGLES)], axis=1)
    pts[~good] = 0.0
    mask, _ = structure_mask(pts, good, runs, link, True, 2 * math.pi / B, P)
    # the disc's own silhouette, excluding the beams where it meets the wall behind it
    core = hits & np.roll(hits, 1) & np.roll(hits, -1)
    assert not mask[core].any()


def test_occluded_edge_is_flagged() -> None:
    front = (2.0, 0.15, 0.2)
    back = (3.5, -0.1, 0.25)  # partly hidden behind front, visible on its right side
    ranges = ray_cast(np.zeros(2), 0.0, ANGLES, [front, back], [], RMAX)
    runs, good, link, _ = clusters(ranges, ANGLES, RMIN, RMAX, P)
    with np.errstate(invalid="ignore"):  # inf * sin(0) on no-return beams, zeroed next
        pts = np.stack([ranges * np.cos(ANGLES), ranges * np.sin(ANGLES)], axis=1)
    pts[~good] = 0.0
    mask, _ = structure_mask(pts, good, runs, link, True, 2 * math.pi / B, P)
    cands = body_candidates(ranges, good, link, mask, mask, True, RMAX, P)
    assert len(cands.beams) == 2
    near = [float(np.min(ranges[b])) for b in cands.beams]
    i_front, i_back = int(np.argmin(near)), int(np.argmax(near))
    assert not cands.occluded[i_front].any()
    # back body: its first (lower-angle) edge is free, its upper edge meets the front body
    assert cands.occluded[i_back].tolist() == [False, True]


def test_partial_field_of_view_edges_are_unknown() -> None:
    angles = np.linspace(-1.0, 1.0, 101)
    ranges = np.full(101, np.inf)
    ranges[:4] = 2.0  # cut by the edge of the field of view
    _, good, link, full = clusters(ranges, angles, RMIN, RMAX, P)
    assert not full
    none = np.zeros(101, bool)
    cands = body_candidates(ranges, good, link, none, none, False, RMAX, P)
    assert cands.occluded.tolist() == [[True, False]]
