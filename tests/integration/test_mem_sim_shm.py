"""sim_world's memory must not grow with the number of local processes that talk to it.

zenoh 1.x has its shared-memory transport on by default: a session gets a 16 MB pool for its
puts over 3 KB to local peers, and a receiver maps the pool of every local sender, resident in
full. A PlanInfo of 360 beams is 3.1 KB, so with 64 agents the sim mapped 64 pools: ~1 GB of
the 1.35 GB RSS the crowd bench once measured. Here a few plan publishers (sessions of
their own with zenoh's default, shared memory on, as a third-party tool's would be) feed one
real sim process; once it has counted their plans, its shared resident memory (``RssShmem`` in
/proc) must stay far below one pool. Every config insetnav builds turns shared memory off.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import zenoh

from deploy.lab.config import LabLayout
from deploy.lab.config import client_config as lab_client
from deploy.lab.config import router_config as lab_router
from deploy.run.router import router_config
from schemas.bus import Inbox, open_bus
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import PlanInfo, ProcessStatus
from schemas.scenario import circle_swap_scenario

from .conftest import client_config

pytestmark = pytest.mark.integration

#: bytes: one zenoh shared-memory pool (the 1.x default ``transport_optimization/pool_size``)
POOL = 16 * 2**20
PUBLISHERS = 3
BEAMS = 360


def _plan(seq: int) -> PlanInfo:
    """A plan as big as the navigator's at 360 beams (over zenoh's 3 KB threshold)."""
    angles = np.linspace(-np.pi, np.pi, BEAMS, endpoint=False, dtype=np.float32)
    return PlanInfo(stamp=0.01 * seq, seq=seq, pose_x=0.0, pose_y=0.0, pose_yaw=0.0,
                    waypoint_x=0.0, waypoint_y=0.0, radius=0.0, mode="forward",
                    status="holding", directions=angles, D=np.full(BEAMS, 0.5, np.float32),
                    compute_ms=1.0)


def _shm_config(endpoint: str) -> zenoh.Config:
    config = client_config(endpoint)
    config.insert_json5("transport/shared_memory/enabled", "true")  # zenoh's default
    return config


def _shared_kb(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    match = re.search(r"^RssShmem:\s+(\d+) kB", status, re.MULTILINE)
    assert match is not None, status
    return int(match.group(1))


def _plans_counted(watch: Inbox) -> int:
    counted = 0
    for item in watch.drain():
        if isinstance(item.msg, ProcessStatus) and item.msg.process == "sim":
            counted = item.msg.received.get("plan", 0)
    return counted


def test_router_and_sim_map_no_shared_memory_of_plan_publishers(tmp_path, children):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = KeySpace("memshm")
    scenario = tmp_path / "swap.toml"
    scenario.write_text(tomli_w.dumps(
        circle_swap_scenario(PUBLISHERS, seed=1).model_dump(mode="json", exclude_none=True)))
    router = children.start("router", "router", "--listen", endpoint)
    sim = children.start("sim", "sim", str(scenario), "--connect", endpoint,
                         "--namespace", keys.ns)
    sent = 0
    with open_bus(client_config(endpoint), keys) as watcher, \
            open_bus(_shm_config(endpoint), keys) as a, \
            open_bus(_shm_config(endpoint), keys) as b, \
            open_bus(_shm_config(endpoint), keys) as c:
        watch = Inbox()
        watcher.subscribe(watch, keys.sim_status(), ProcessStatus, "status")
        pubs = [bus.publisher(keys.robot_plan(f"r{i + 1}"), PlanInfo, express=True)
                for i, bus in enumerate((a, b, c))]
        counted, deadline = 0, time.monotonic() + 30.0
        while counted < 20 * PUBLISHERS and time.monotonic() < deadline:
            assert sim.poll() is None, children.log("sim")
            sent += 1
            for pub in pubs:
                pub.put(_plan(sent))
            time.sleep(0.05)
            counted = max(counted, _plans_counted(watch))
        assert counted >= 20 * PUBLISHERS, (counted, children.log("sim"))
        shared_kb = {"router": _shared_kb(router.pid), "sim": _shared_kb(sim.pid)}
    # both take the plans as plain bytes: no publisher's pool is mapped
    for name, kb in shared_kb.items():
        assert kb * 1024 < POOL // 4, (
            f"{name} maps {kb / 1024:.1f} MB of shared memory after {counted} plans from "
            f"{PUBLISHERS} sessions (one zenoh pool is {POOL / 2**20:.0f} MB)")


def test_every_config_insetnav_builds_turns_shared_memory_off(tmp_path):
    assert zenoh.Config().get_json("transport/shared_memory/enabled") == "true"  # the default
    config = client_config("tcp/127.0.0.1:7447")
    assert config.get_json("transport/shared_memory/enabled") == "false"
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert router_config("tcp/127.0.0.1:7447").get_json(
        "transport/shared_memory/enabled") == "false"
    layout = LabLayout()
    assert lab_router(layout, [], "/f", "ns")["transport"]["shared_memory"] == {"enabled": False}
    assert lab_client(layout, "u", "p", "/f")["transport"]["shared_memory"] == {"enabled": False}
    file = tmp_path / "lab.json5"
    file.write_text('{"mode": "client", "scouting": {"multicast": {"enabled": false}}}')
    from_file = zenoh_config(ConnectOptions(config_file=str(file)))
    assert from_file.get_json("transport/shared_memory/enabled") == "false"
