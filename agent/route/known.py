"""What the static map says about a scan: which returns lie on known walls and obstacles.

A return within ``tolerance_m`` of a segment or on the rim of a circle of the map is static
structure, whatever the perception made of it: a wall end seen edge-on that fits no disc, or
a pillar tracked as a standing body. The planner then treats it as a wall (never swept,
never a reason to yield). Only the map's segments and circles are used; a map file's grid is
not (its cells are too coarse to tell a wall from a person leaning on it).

The same geometry also joins the scan as static obstacles (:func:`make_map_points`): a LiDAR
misses a thin wall it sees edge-on (a door jamb from inside the door), and what it misses
the planner would plan a disc across. Nav2 keeps its static map in the costmap for the same
reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from agent.route.params import RouteParams

__all__ = ["MAP_POINT_SPACING_M", "ON_MAP_TOLERANCE_M", "MapPoints", "make_map_points",
           "make_on_map"]

#: m: a return this close to the map's geometry is the map's (2 sigma of range noise and
#: pose error, with room for the map's own error)
ON_MAP_TOLERANCE_M = 0.05

#: m between the points that stand for the map's geometry: a disc of radius r >= 0.1 m that
#: keeps r from every point reaches at most s^2 / (8 r) = 0.5 mm past the line between two
MAP_POINT_SPACING_M = 0.02

OnMap = Callable[[np.ndarray], np.ndarray]
MapPoints = Callable[[np.ndarray, float], np.ndarray]


def make_on_map(params: RouteParams, tolerance_m: float = ON_MAP_TOLERANCE_M) -> OnMap | None:
    """A function of world points (B, 2) m -> (B,) bool, True on the map's geometry; None
    without segments or circles (or with the route disabled)."""
    seg = np.asarray(params.segments, dtype=np.float64).reshape(-1, 4)
    circ = np.asarray(params.circles, dtype=np.float64).reshape(-1, 3)
    if not params.enabled or (seg.shape[0] == 0 and circ.shape[0] == 0):
        return None
    a, d = seg[:, :2], seg[:, 2:] - seg[:, :2]
    dd = np.einsum("ij,ij->i", d, d)

    def on_map(points: np.ndarray) -> np.ndarray:
        near = np.zeros(points.shape[0], dtype=bool)
        if seg.shape[0]:
            rel = points[:, None, :] - a[None, :, :]  # (B, S, 2)
            t = np.clip(np.einsum("bsk,sk->bs", rel, d) / dd[None, :], 0.0, 1.0)
            gap = rel - t[:, :, None] * d[None, :, :]
            near |= (np.hypot(gap[..., 0], gap[..., 1]) <= tolerance_m).any(axis=1)
        if circ.shape[0]:
            dist = np.hypot(points[:, None, 0] - circ[None, :, 0],
                            points[:, None, 1] - circ[None, :, 1])
            near |= (np.abs(dist - circ[None, :, 2]) <= tolerance_m).any(axis=1)
        return near

    return on_map


def _sampled(seg: np.ndarray, circ: np.ndarray, spacing_m: float) -> np.ndarray:
    """(K, 2) m: both ends of every segment and points at most spacing_m apart between, and
    points at most spacing_m apart (chord) around every circle."""
    parts = [np.zeros((0, 2))]
    for x1, y1, x2, y2 in seg:
        k = max(1, math.ceil(math.hypot(x2 - x1, y2 - y1) / spacing_m))
        t = np.linspace(0.0, 1.0, k + 1)[:, None]
        parts.append(np.array([x1, y1]) + t * np.array([x2 - x1, y2 - y1]))
    for cx, cy, r in circ:
        k = max(8, math.ceil(2.0 * math.pi * r / spacing_m))
        a = 2.0 * math.pi * np.arange(k) / k
        parts.append(np.column_stack((cx + r * np.cos(a), cy + r * np.sin(a))))
    return np.concatenate(parts)


def make_map_points(params: RouteParams,
                    spacing_m: float = MAP_POINT_SPACING_M) -> MapPoints | None:
    """A function of a pose (3,) ``[x, y, yaw]`` world and a reach (m) -> (K, 2) m: the
    map's segments and circle rims as points at most ``spacing_m`` apart, those within reach
    of the pose, in the frame of that pose (x ahead). None without segments or circles, with
    the route disabled, or with ``params.map_obstacles`` off."""
    seg = np.asarray(params.segments, dtype=np.float64).reshape(-1, 4)
    circ = np.asarray(params.circles, dtype=np.float64).reshape(-1, 3)
    if (not params.enabled or not params.map_obstacles
            or (seg.shape[0] == 0 and circ.shape[0] == 0)):
        return None
    world = _sampled(seg, circ, spacing_m)

    def map_points(pose: np.ndarray, reach: float) -> np.ndarray:
        rel = world - pose[:2]
        near = rel[np.einsum("ij,ij->i", rel, rel) <= reach * reach]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.column_stack((c * near[:, 0] + s * near[:, 1], -s * near[:, 0] + c * near[:, 1]))

    return map_points
