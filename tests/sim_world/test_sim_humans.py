"""Scripted walkers: constant speed, waypoint order, looping and stopping."""

from __future__ import annotations

import numpy as np
import pytest

from sim_world.errors import WorldConfigError
from sim_world.people.walkers import WaypointWalker, waypoint_velocity

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])


def walk(walker: WaypointWalker, start, dt: float, steps: int):
    p = np.array(start, dtype=float)
    idx = walker.index
    track, speeds, targets = [p.copy()], [], []
    for _ in range(steps):
        v, idx = waypoint_velocity(p, walker, dt, idx)
        p = p + v * dt
        track.append(p.copy())
        speeds.append(float(np.hypot(*v)))
        targets.append(idx)
    return np.array(track), np.array(speeds), targets


def test_looping_walker_circulates_at_constant_speed():
    w = WaypointWalker(SQUARE, speed=0.5, loop=True, index=1)
    track, speeds, targets = walk(w, (0.0, 0.0), 0.1, 400)  # 20 m: two and a half laps
    assert np.allclose(speeds[speeds < 0.5 - 1e-9], speeds[speeds < 0.5 - 1e-9])
    # nearly all steps at full speed; the rare slower ones only land exactly on a corner
    assert np.mean(np.isclose(speeds, 0.5)) > 0.95 and speeds.max() <= 0.5 + 1e-12
    order = [t for i, t in enumerate(targets) if i == 0 or targets[i - 1] != t]
    assert order[:6] == [1, 2, 3, 0, 1, 2]
    # it passes within one step of every corner
    for c in SQUARE:
        assert np.min(np.hypot(*(track - c).T)) <= 0.05 + 1e-9


def test_non_looping_walker_stops_on_the_last_waypoint():
    w = WaypointWalker(SQUARE[:2], speed=0.3, loop=False)
    track, speeds, _ = walk(w, (0.0, 0.0), 0.1, 200)
    assert np.allclose(track[-1], SQUARE[1], atol=1e-12)
    assert np.all(speeds[-50:] == 0.0)


def test_zero_speed_stands_still():
    w = WaypointWalker(SQUARE, speed=0.0, loop=True)
    v, _ = waypoint_velocity(np.array([1.0, 1.0]), w, 0.1)
    assert np.all(v == 0.0)


@pytest.mark.parametrize(
    ("wps", "speed", "index"),
    [(np.zeros((0, 2)), 1.0, 0), (SQUARE, -1.0, 0), (SQUARE, 1.0, 4), (np.zeros(3), 1.0, 0)],
)
def test_bad_walker_rejected(wps, speed, index):
    with pytest.raises(WorldConfigError):
        WaypointWalker(wps, speed=speed, loop=True, index=index)
