"""Messages to Foxglove scene messages (pure: values in, foxglove message objects out).

Frames (REP-103, z up): bodies and plans are drawn in ``world``; each robot has
``ID/base_link`` (its pose) and ``ID/<scan frame>`` (its LiDAR, at the base for the
simulated TurtleBot3), so that every robot's scan is shown in its own frame and Foxglove
places it with the transforms of :func:`pose_transforms`.

Scene topics (one SceneUpdate stream each, since Foxglove keys entities per topic):

* :data:`BODIES_TOPIC`: robots and humans as discs with a heading arrow and their id;
  every update replaces the whole set (bodies may leave).
* :data:`PLANS_TOPIC`: per robot the adopted invariant set (a circle of ``radius`` about the
  pose at the scan stamp), the waypoint W and the segment to it, coloured by plan status.
* :data:`GOALS_TOPIC`: per robot its goal as an x with the tolerance circle.
* :data:`STATIC_TOPIC`: walls on the bounds and static obstacles of a scenario.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from foxglove.messages import LaserScan as FoxgloveLaserScan

from schemas.messages import Goal, LaserScan, PlanInfo, Pose2D, WorldState
from schemas.scenario import WorldConfig

__all__ = [
    "BODIES_TOPIC",
    "CIRCLE_POINTS",
    "GOALS_TOPIC",
    "PLANS_TOPIC",
    "STATIC_TOPIC",
    "TF_TOPIC",
    "WORLD_FRAME",
    "bodies_update",
    "circle_points",
    "goal_update",
    "log_time_ns",
    "plan_update",
    "pose_transforms",
    "robot_frame",
    "scan_message",
    "scan_topic",
    "static_update",
    "timestamp",
    "yaw_quaternion",
]

BODIES_TOPIC: Final = "/scene/bodies"
PLANS_TOPIC: Final = "/scene/plans"
GOALS_TOPIC: Final = "/scene/goals"
STATIC_TOPIC: Final = "/scene/static"
TF_TOPIC: Final = "/tf"
WORLD_FRAME: Final = "world"
#: vertices of a drawn circle (a closed line loop)
CIRCLE_POINTS: Final = 64

_DISC_HEIGHT = 0.04  # m: bodies are flat discs at floor level
_ROBOT = Color(r=0.12, g=0.47, b=0.71, a=0.9)
_HUMAN = Color(r=0.9, g=0.5, b=0.1, a=0.9)
_ARROW = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_TEXT = Color(r=0.1, g=0.1, b=0.1, a=1.0)
_WAYPOINT = Color(r=0.2, g=0.7, b=0.2, a=1.0)
_GOAL = Color(r=0.8, g=0.1, b=0.1, a=1.0)
_STATIC = Color(r=0.35, g=0.35, b=0.35, a=1.0)
_STATUS_COLOURS: Final[dict[str, Color]] = {
    "ok": Color(r=0.2, g=0.7, b=0.2, a=0.9),
    "latched": Color(r=0.2, g=0.5, b=0.9, a=0.9),
    "holding": Color(r=0.9, g=0.7, b=0.1, a=0.9),
    "margin_relaxed": Color(r=0.9, g=0.4, b=0.1, a=0.9),
    "stalled": Color(r=0.9, g=0.1, b=0.1, a=0.9),
    "escape": Color(r=0.7, g=0.2, b=0.8, a=0.9),
    "dodge": Color(r=0.1, g=0.8, b=0.8, a=0.9),
}


def timestamp(stamp: float) -> Timestamp:
    """A message stamp (s, >= 0) as a Foxglove Timestamp (whole ns)."""
    ns = log_time_ns(stamp)
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def log_time_ns(stamp: float) -> int:
    """A message stamp (s) as integer nanoseconds, the MCAP log time."""
    return max(0, round(stamp * 1e9))


def robot_frame(robot_id: str, link: str) -> str:
    """The per-robot frame ``ID/link`` (``base_link``, ``base_scan``, ...)."""
    return f"{robot_id}/{link}"


def scan_topic(robot_id: str) -> str:
    return f"/scan/{robot_id}"


def yaw_quaternion(yaw: float) -> Quaternion:
    """Rotation by ``yaw`` rad about +z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw_quaternion(yaw))


def circle_points(cx: float, cy: float, radius: float, n: int = CIRCLE_POINTS) -> np.ndarray:
    """(n, 2) m: vertices of a circle of ``radius`` m about (cx, cy), counter-clockwise."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a)])


def _points(xy: np.ndarray, z: float = 0.0) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=z) for x, y in xy]


def bodies_update(state: WorldState) -> SceneUpdate:
    """Every body of ``state`` as a disc, heading arrow and id; replaces the previous set."""
    ts = timestamp(state.stamp)
    entities = []
    for body in state.bodies:
        colour = _ROBOT if body.kind == "robot" else _HUMAN
        d = 2.0 * body.radius
        entities.append(SceneEntity(
            timestamp=ts, frame_id=WORLD_FRAME, id=f"{body.kind}/{body.id}",
            cylinders=[CylinderPrimitive(
                pose=_pose(body.x, body.y, 0.5 * _DISC_HEIGHT, body.yaw),
                size=Vector3(x=d, y=d, z=_DISC_HEIGHT), bottom_scale=1.0, top_scale=1.0,
                color=colour)],
            arrows=[ArrowPrimitive(
                pose=_pose(body.x, body.y, _DISC_HEIGHT + 0.01, body.yaw),
                shaft_length=0.7 * body.radius, shaft_diameter=0.15 * body.radius,
                head_length=0.3 * body.radius, head_diameter=0.35 * body.radius,
                color=_ARROW)],
            texts=[TextPrimitive(
                pose=_pose(body.x, body.y, _DISC_HEIGHT + 0.15), billboard=True,
                font_size=14.0, scale_invariant=True, color=_TEXT, text=body.id)],
        ))
    return SceneUpdate(
        deletions=[SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.All)],
        entities=entities)


def plan_update(robot_id: str, plan: PlanInfo) -> SceneUpdate:
    """The invariant set (circle of ``plan.radius`` about the pose at the scan stamp), the
    waypoint and the segment pose -> waypoint of one robot; replaces its previous plan."""
    colour = _STATUS_COLOURS[plan.status]
    ring = circle_points(plan.pose_x, plan.pose_y, plan.radius)
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(plan.stamp), frame_id=WORLD_FRAME, id=f"plan/{robot_id}",
        lines=[
            LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.015,
                          points=_points(ring, 0.005), color=colour),
            LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.01,
                          points=_points(np.array([[plan.pose_x, plan.pose_y],
                                                   [plan.waypoint_x, plan.waypoint_y]]), 0.005),
                          color=_WAYPOINT),
        ],
        spheres=[SpherePrimitive(pose=_pose(plan.waypoint_x, plan.waypoint_y, 0.02),
                                 size=Vector3(x=0.04, y=0.04, z=0.04), color=_WAYPOINT)],
    )])


def goal_update(robot_id: str, goal: Goal) -> SceneUpdate:
    """A robot's goal: an x of half-width 0.08 m and its tolerance circle; replaces the last."""
    h = 0.08
    x, y = goal.x, goal.y
    cross = np.array([[x - h, y - h], [x + h, y + h], [x - h, y + h], [x + h, y - h]])
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(goal.stamp), frame_id=WORLD_FRAME, id=f"goal/{robot_id}",
        lines=[
            LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.015,
                          points=_points(cross, 0.005), color=_GOAL),
            LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.005,
                          points=_points(circle_points(x, y, goal.tolerance, 32), 0.005),
                          color=_GOAL),
        ],
        texts=[TextPrimitive(pose=_pose(x, y, 0.1), billboard=True, font_size=12.0,
                             scale_invariant=True, color=_GOAL, text=robot_id)],
    )])


def static_update(world: WorldConfig, stamp: float = 0.0) -> SceneUpdate:
    """Walls on the bounds (when ``world.walls``), segment and circle obstacles."""
    ts = timestamp(stamp)
    segments = [np.asarray(s, dtype=np.float64).reshape(2, 2) for s in world.segments()]
    xmin, ymin, xmax, ymax = world.bounds
    outline = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineLoop,
                           thickness=0.03 if world.walls else 0.005,
                           points=_points(outline), color=_STATIC)]
    if segments:
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.03,
                                   points=_points(np.vstack(segments)), color=_STATIC))
    cylinders = [CylinderPrimitive(pose=_pose(float(cx), float(cy), 0.15),
                                   size=Vector3(x=2.0 * r, y=2.0 * r, z=0.3),
                                   bottom_scale=1.0, top_scale=1.0, color=_STATIC)
                 for cx, cy, r in world.circles()]
    return SceneUpdate(entities=[SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id="static",
                                             lines=lines, cylinders=cylinders)])


def pose_transforms(robot_id: str, pose: Pose2D, scan_frame: str = "base_scan"
                    ) -> FrameTransforms:
    """``pose.frame_id`` -> ``ID/base_link`` at the pose, and ``ID/base_link`` ->
    ``ID/scan_frame`` (identity: the simulated LiDAR sits at the base centre)."""
    ts = timestamp(pose.stamp)
    base = robot_frame(robot_id, "base_link")
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=ts, parent_frame_id=pose.frame_id, child_frame_id=base,
                       translation=Vector3(x=pose.x, y=pose.y, z=0.0),
                       rotation=yaw_quaternion(pose.yaw)),
        FrameTransform(timestamp=ts, parent_frame_id=base,
                       child_frame_id=robot_frame(robot_id, scan_frame),
                       translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=yaw_quaternion(0.0)),
    ])


def scan_message(robot_id: str, scan: LaserScan) -> FoxgloveLaserScan:
    """A scan in its robot's own frame ``ID/<scan.frame_id>``; ranges kept as measured
    (REP-117 +inf/-inf/NaN included: Foxglove draws no point for them)."""
    return FoxgloveLaserScan(
        timestamp=timestamp(scan.stamp), frame_id=robot_frame(robot_id, scan.frame_id),
        pose=_pose(0.0, 0.0), start_angle=scan.angle_min, end_angle=scan.angle_max,
        ranges=scan.ranges.astype(np.float64).tolist())
