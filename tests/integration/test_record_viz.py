"""``insetnav record`` and ``insetnav viz`` as processes over zenoh on loopback."""

from __future__ import annotations

import asyncio
import json
import signal
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
import zenoh
from mcap.reader import make_reader

from schemas.bus import Bus
from schemas.connect import free_port
from schemas.keys import KeySpace
from schemas.messages import BodyState, Goal, PlanInfo, Pose2D, WorldState

from .conftest import Children

pytestmark = pytest.mark.integration

KEYS = KeySpace("insetnav")


def _state(k: int) -> WorldState:
    return WorldState(stamp=0.05 * k, step=k, bodies=[
        BodyState(id="r1", kind="robot", x=0.01 * k, y=0.0, yaw=0.0, v=0.2, omega=0.0,
                  vx=0.2, vy=0.0, radius=0.105)])


def _plan(k: int) -> PlanInfo:
    return PlanInfo(stamp=0.2 * k, seq=k, pose_x=0.0, pose_y=0.0, pose_yaw=0.0,
                    waypoint_x=0.1, waypoint_y=0.0, radius=0.25, mode="forward", status="ok",
                    directions=np.zeros(3), D=np.ones(3), compute_ms=1.0)


def _wait_alive(bus: Bus, key: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if bus.alive(key, timeout_s=0.5):
            return
        time.sleep(0.1)
    raise AssertionError(f"{key} never came up")


def test_recorder_writes_every_message_and_closes_cleanly_on_sigterm(
        tmp_path: Path, router: tuple[str, zenoh.Session], children: Children):
    endpoint, session = router
    bus = Bus(session, KEYS)
    goal_pub = bus.latched_publisher(KEYS.robot_goal("r1"), Goal)
    goal_pub.put(Goal(stamp=0.0, x=1.0, y=0.0))  # before the recorder: must still be recorded
    state_pub = bus.publisher(KEYS.sim_state(), WorldState)
    plan_pub = bus.publisher(KEYS.robot_plan("r1"), PlanInfo)
    pose_pub = bus.publisher(KEYS.robot_pose("r1"), Pose2D)
    out = tmp_path / "run.mcap"
    scenario = Path(__file__).resolve().parents[2] / "deploy/scenarios/swap8.toml"
    proc = children.start("record", "record", "--out", str(out), "--scenario", str(scenario),
                          "--connect", endpoint)
    _wait_alive(bus, KEYS.alive("recorder", "mcap"))
    time.sleep(0.5)  # routes to its subscribers
    for k in range(100):
        state_pub.put(_state(k))
        pose_pub.put(Pose2D(stamp=0.05 * k, x=0.01 * k, y=0.0, yaw=0.0))
        if k % 4 == 0:
            plan_pub.put(_plan(k // 4))
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0, children.log("record")
    bus.close()
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "not closed cleanly"
        counts = {c.topic: (summary.schemas[c.schema_id].name,
                            summary.statistics.channel_message_counts.get(cid, 0))
                  for cid, c in summary.channels.items()}
        names = [a.name for a in reader.iter_attachments()]
        meta = [m.metadata for m in reader.iter_metadata()]
    assert counts["/insetnav/sim/state"] == ("insetnav/WorldState", 100)
    assert counts["/insetnav/robot/r1/pose"] == ("insetnav/Pose2D", 100)
    assert counts["/insetnav/robot/r1/plan"] == ("insetnav/PlanInfo", 25)
    assert counts["/insetnav/robot/r1/goal"] == ("insetnav/Goal", 1)
    assert counts["/scene/bodies"] == ("foxglove.SceneUpdate", 100)
    assert counts["/scene/plans"] == ("foxglove.SceneUpdate", 25)
    assert counts["/tf"] == ("foxglove.FrameTransforms", 100)
    assert counts["/scene/static"] == ("foxglove.SceneUpdate", 1)
    assert counts["/scene/goals"][1] >= 1
    assert names == ["scenario.toml"]
    assert meta[0]["scenario"] == "swap8" and meta[0]["namespace"] == "insetnav"


async def _watch(url: str, want: set[str], timeout_s: float) -> tuple[set[str], dict[str, int]]:
    """Connect as a Foxglove client: collect advertised topics, subscribe to ``want``,
    count the binary messages received per topic."""
    topics: dict[int, str] = {}
    got: dict[str, int] = {}
    subscribed: dict[int, str] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (want <= set(got)):
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        topics[ch["id"]] = ch["topic"]
                        if ch["topic"] in want:
                            sub_id = len(subscribed) + 1
                            subscribed[sub_id] = ch["topic"]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": sub_id, "channelId": ch["id"]}]}))
            elif frame[0] == 0x01:  # message data: opcode, subscription id, log time, payload
                (sub_id,) = struct.unpack_from("<I", frame, 1)
                topic = subscribed[sub_id]
                got[topic] = got.get(topic, 0) + 1
    return set(topics.values()), got


def test_viz_serves_the_scene_to_a_websocket_client(
        router: tuple[str, zenoh.Session], children: Children):
    endpoint, session = router
    bus = Bus(session, KEYS)
    port = free_port()
    children.start("viz", "viz", "--port", str(port), "--connect", endpoint)
    _wait_alive(bus, KEYS.alive("viz", "foxglove"))
    state_pub = bus.publisher(KEYS.sim_state(), WorldState)
    plan_pub = bus.publisher(KEYS.robot_plan("r1"), PlanInfo)
    time.sleep(0.5)
    for k in range(5):  # advertises the channels (they are created on first message)
        state_pub.put(_state(k))
        plan_pub.put(_plan(k))
    time.sleep(0.5)

    async def client_and_feed() -> tuple[set[str], dict[str, int]]:
        async def feed() -> None:
            for k in range(5, 200):
                state_pub.put(_state(k))
                plan_pub.put(_plan(k))
                await asyncio.sleep(0.02)
        feeder = asyncio.ensure_future(feed())
        try:
            return await _watch(f"ws://127.0.0.1:{port}",
                                {"/scene/bodies", "/scene/plans", "/insetnav/sim/state"}, 8.0)
        finally:
            feeder.cancel()

    advertised, got = asyncio.run(client_and_feed())
    bus.close()
    assert {"/scene/bodies", "/scene/plans", "/insetnav/sim/state",
            "/insetnav/robot/r1/plan"} <= advertised
    assert got.get("/scene/bodies", 0) > 0 and got.get("/scene/plans", 0) > 0
    assert got.get("/insetnav/sim/state", 0) > 0
