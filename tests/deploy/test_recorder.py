"""Scene conversion (decoded back from protobuf) and the recorder's MCAP file (read back with
the ``mcap`` reader): channels, schemas, message counts, contents."""

from __future__ import annotations

import json
import math
from pathlib import Path

import foxglove
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from deploy.record import scene
from deploy.record.recorder import SceneLogger, json_schema
from schemas.keys import KeySpace
from schemas.messages import (
    MESSAGE_TYPES,
    AgentStatus,
    BodyState,
    Goal,
    LaserScan,
    PlanInfo,
    Pose2D,
    WorldState,
)
from schemas.scenario import WorldConfig

coord = st.floats(-50.0, 50.0, allow_nan=False)
yaw = st.floats(-10.0, 10.0, allow_nan=False)
KEYS = KeySpace("insetnav")


def _proto(message: object) -> object:
    """A foxglove message object decoded back with protobuf, from its own schema."""
    schema = type(message).get_schema()  # type: ignore[attr-defined]
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in files.file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(message.encode())  # type: ignore[attr-defined]


def _quat_yaw(q: object) -> float:
    # yaw of a rotation about z, from the quaternion's definition (not from our formula)
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _plan(x: float, y: float, r: float, wx: float, wy: float, stamp: float = 1.0,
          status: str = "ok") -> PlanInfo:
    return PlanInfo(stamp=stamp, seq=1, pose_x=x, pose_y=y, pose_yaw=0.0, waypoint_x=wx,
                    waypoint_y=wy, radius=r, mode="forward", status=status,
                    directions=np.linspace(-1, 1, 5), D=np.ones(5), compute_ms=0.5)


def _state(stamp: float, bodies: list[tuple[str, str, float, float, float, float]]
           ) -> WorldState:
    return WorldState(stamp=stamp, step=int(stamp * 100), bodies=[
        BodyState(id=i, kind=k, x=x, y=y, yaw=a, v=0.1, omega=0.0, vx=0.1 * math.cos(a),
                  vy=0.1 * math.sin(a), radius=r) for i, k, x, y, a, r in bodies])


def _scan(stamp: float, ranges: list[float]) -> LaserScan:
    n = len(ranges)
    inc = 2.0 * math.pi / n
    return LaserScan(stamp=stamp, angle_min=0.0, angle_max=inc * (n - 1), angle_increment=inc,
                     time_increment=0.0, scan_time=0.2, range_min=0.1, range_max=8.0,
                     ranges=np.array(ranges))


@settings(max_examples=60, deadline=None)
@given(x=coord, y=coord, r=st.floats(0.0, 5.0), wx=coord, wy=coord,
       stamp=st.floats(0.0, 1e6))
def test_plan_circle_is_the_invariant_set_about_the_pose(x, y, r, wx, wy, stamp):
    m = _proto(scene.plan_update("r7", _plan(x, y, r, wx, wy, stamp)))
    (entity,) = m.entities
    assert entity.id == "plan/r7" and entity.frame_id == "world"
    assert abs(entity.timestamp.seconds + entity.timestamp.nanos * 1e-9 - stamp) < 1e-6
    ring, segment = entity.lines
    assert ring.type == 1  # LINE_LOOP
    pts = np.array([(p.x, p.y) for p in ring.points])
    assert pts.shape == (scene.CIRCLE_POINTS, 2)
    # every vertex on the circle, and the vertices go all the way round
    np.testing.assert_allclose(np.hypot(pts[:, 0] - x, pts[:, 1] - y), r, atol=1e-9)
    if r > 1e-3:
        angles = np.sort(np.arctan2(pts[:, 1] - y, pts[:, 0] - x))
        assert np.diff(np.r_[angles, angles[0] + 2 * math.pi]).max() < 2.1 * math.pi / 64
    assert [(p.x, p.y) for p in segment.points] == [(x, y), (wx, wy)]
    (sphere,) = entity.spheres
    assert (sphere.pose.position.x, sphere.pose.position.y) == (wx, wy)


@settings(max_examples=60, deadline=None)
@given(x=coord, y=coord, a=yaw)
def test_pose_transforms_place_base_and_scan_frames(x, y, a):
    m = _proto(scene.pose_transforms("r2", Pose2D(stamp=3.0, x=x, y=y, yaw=a)))
    base, lidar = m.transforms
    assert (base.parent_frame_id, base.child_frame_id) == ("world", "r2/base_link")
    assert (base.translation.x, base.translation.y, base.translation.z) == (x, y, 0.0)
    q = base.rotation
    assert math.isclose(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0, rel_tol=1e-12)
    wrapped = math.atan2(math.sin(a), math.cos(a))
    assert abs(math.remainder(_quat_yaw(q) - wrapped, 2 * math.pi)) < 1e-9
    assert (lidar.parent_frame_id, lidar.child_frame_id) == ("r2/base_link", "r2/base_scan")


@settings(max_examples=40, deadline=None)
@given(bodies=st.lists(st.tuples(coord, coord, yaw, st.floats(0.05, 1.0)), min_size=0,
                       max_size=6))
def test_bodies_are_discs_with_heading_arrows_and_ids(bodies):
    rows = [(f"b{i}", "robot" if i % 2 else "human", x, y, a, r)
            for i, (x, y, a, r) in enumerate(bodies)]
    m = _proto(scene.bodies_update(_state(2.0, rows)))
    assert len(m.deletions) == 1 and m.deletions[0].type == 1  # ALL: bodies may leave
    assert len(m.entities) == len(rows)
    for entity, (bid, kind, x, y, a, r) in zip(m.entities, rows, strict=True):
        assert entity.id == f"{kind}/{bid}"
        (disc,) = entity.cylinders
        assert (disc.pose.position.x, disc.pose.position.y) == (x, y)
        assert math.isclose(disc.size.x, 2 * r) and math.isclose(disc.size.y, 2 * r)
        (arrow,) = entity.arrows
        tip = arrow.shaft_length + arrow.head_length
        assert math.isclose(tip, r)  # the arrow reaches the rim, pointing along the heading
        assert abs(math.remainder(_quat_yaw(arrow.pose.orientation) - a, 2 * math.pi)) < 1e-9
        assert entity.texts[0].text == bid


def test_scan_keeps_special_ranges_in_the_robots_own_frame():
    ranges = [1.0, math.inf, -math.inf, math.nan, 2.5, 0.3]
    m = _proto(scene.scan_message("r3", _scan(4.25, ranges)))
    assert m.frame_id == "r3/base_scan"
    assert m.start_angle == 0.0 and math.isclose(m.end_angle, 5 * 2 * math.pi / 6)
    got = np.array(m.ranges)
    np.testing.assert_array_equal(got, np.array(ranges, dtype=np.float32).astype(np.float64))


def test_static_scene_has_walls_segments_and_circles():
    world = WorldConfig.model_validate({
        "bounds": (-2.0, -1.0, 3.0, 4.0), "walls": True,
        "obstacles": [{"kind": "circle", "x": 0.5, "y": 0.5, "r": 0.3},
                      {"kind": "segment", "x1": -1.0, "y1": 2.0, "x2": 1.0, "y2": 2.0}]})
    (entity,) = _proto(scene.static_update(world)).entities
    outline, walls = entity.lines
    assert {(p.x, p.y) for p in outline.points} == {(-2, -1), (3, -1), (3, 4), (-2, 4)}
    assert [(p.x, p.y) for p in walls.points] == [(-1, 2), (1, 2)]
    (disc,) = entity.cylinders
    assert (disc.pose.position.x, disc.pose.position.y, disc.size.x) == (0.5, 0.5, 0.6)


def test_every_message_type_has_a_json_schema_named_by_its_tag():
    for model in MESSAGE_TYPES:
        schema = json_schema(model)
        doc = json.loads(schema.data)
        assert schema.name == model.TYPE_TAG and schema.encoding == "jsonschema"
        assert set(doc["properties"]) == set(model.model_fields)


def _record(path: Path, messages: list[tuple[str, object]], world: WorldConfig | None) -> dict:
    context = foxglove.Context()
    with foxglove.open_mcap(path, context=context):
        logger = SceneLogger(context, KEYS, world)
        logger.log_static(0.0)
        for key, msg in messages:
            logger.log(key, msg)  # type: ignore[arg-type]
    return dict(logger.counts)


def test_mcap_holds_json_and_scene_channels_with_their_schemas_and_counts(tmp_path: Path):
    world = WorldConfig.model_validate({"bounds": (-2.0, -2.0, 2.0, 2.0)})
    msgs: list[tuple[str, object]] = [(KEYS.robot_goal("r1"), Goal(stamp=0.0, x=1.0, y=0.5))]
    for k in range(10):
        t = 0.05 * k
        msgs.append((KEYS.sim_state(), _state(t, [("r1", "robot", t, 0.0, 0.0, 0.105),
                                                  ("h1", "human", 0.0, 1.0, 0.0, 0.25)])))
        msgs.append((KEYS.robot_pose("r1"), Pose2D(stamp=t, x=t, y=0.0, yaw=0.0)))
        if k % 4 == 0:
            msgs.append((KEYS.robot_scan("r1"), _scan(t, [1.0, math.inf, 2.0, 3.0])))
            msgs.append((KEYS.robot_plan("r1"), _plan(t, 0.0, 0.2, t + 0.1, 0.0, t)))
    msgs.append((KEYS.robot_status("r1"), AgentStatus(
        stamp=0.45, robot_id="r1", state="navigating", goal_x=1.0, goal_y=0.5,
        distance_to_goal=0.6, speed=0.1, plans=3, compute_ms_median=0.5, compute_ms_p99=0.5,
        latency_ms_median=0.0, latency_ms_p99=0.0, deadline_misses=0, rejected={})))
    path = tmp_path / "run.mcap"
    counts = _record(path, msgs, world)
    expected = {
        "/insetnav/sim/state": ("insetnav/WorldState", "json", 10),
        "/insetnav/robot/r1/pose": ("insetnav/Pose2D", "json", 10),
        "/insetnav/robot/r1/scan": ("insetnav/LaserScan", "json", 3),
        "/insetnav/robot/r1/plan": ("insetnav/PlanInfo", "json", 3),
        "/insetnav/robot/r1/goal": ("insetnav/Goal", "json", 1),
        "/insetnav/robot/r1/status": ("insetnav/AgentStatus", "json", 1),
        "/scene/bodies": ("foxglove.SceneUpdate", "protobuf", 10),
        "/scene/plans": ("foxglove.SceneUpdate", "protobuf", 3),
        "/scene/goals": ("foxglove.SceneUpdate", "protobuf", 1),
        "/scene/static": ("foxglove.SceneUpdate", "protobuf", 1),
        "/tf": ("foxglove.FrameTransforms", "protobuf", 10),
        "/scan/r1": ("foxglove.LaserScan", "protobuf", 3),
    }
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None  # closed cleanly
        seen = {}
        for cid, channel in summary.channels.items():
            schema = summary.schemas[channel.schema_id]
            seen[channel.topic] = (schema.name, channel.message_encoding,
                                   summary.statistics.channel_message_counts.get(cid, 0))
        assert seen == expected
        assert counts == {topic: n for topic, (_, _, n) in expected.items()}
        decoded = list(reader.iter_decoded_messages(topics=["/scene/plans", "/scan/r1"],
                                                    log_time_order=True))
    plans = [m for _, c, _, m in decoded if c.topic == "/scene/plans"]
    assert [round(p.entities[0].lines[0].points[0].x, 9) for p in plans] == [0.2, 0.4, 0.6]  # x + r
    scans = [(msg.log_time, m) for _, c, msg, m in decoded if c.topic == "/scan/r1"]
    assert [t for t, _ in scans] == [0, 200_000_000, 400_000_000]  # log time = stamp
    assert math.isinf(scans[0][1].ranges[1])  # kept exactly in the Foxglove copy
    with path.open("rb") as f:
        raw = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages(
            topics=["/insetnav/robot/r1/scan"])]
    assert raw[0]["ranges"] == [1.0, None, 2.0, 3.0]  # JSON has no inf: null


@pytest.mark.parametrize("status", ["ok", "latched", "holding", "margin_relaxed", "stalled",
                                    "escape", "dodge"])
def test_every_plan_status_has_a_colour(status: str):
    (entity,) = _proto(scene.plan_update("r1", _plan(0, 0, 1, 0, 0, status=status))).entities
    assert entity.lines[0].color.a > 0
