"""insetnav bench crowd: a 2-agent real-time run of a few seconds (JSON shape), and the /proc
readers against what this process knows about itself."""

from __future__ import annotations

import json
import os
import resource
import threading
import time

import pytest

from deploy.bench_crowd import proc_sample, role_of
from deploy.cli import main


@pytest.mark.integration
def test_json_shape(capsys, tmp_path) -> None:
    argv = ["bench", "crowd", "--json", "--agents", "2", "--duration", "4", "--warmup", "1",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    (case,) = out["cases"]
    required = {"agents", "deadline_miss_rate", "latency_ms_median", "latency_ms_p99",
                "cpu_per_agent", "rss_mb_per_agent", "collisions", "finished"}
    assert required <= set(case)
    assert case["agents"] == 2 and case["agents_reporting"] == 2
    assert isinstance(case["finished"], bool) and case["collisions"] >= 0
    assert 0 < case["cpu_per_agent"] < 2 and case["rss_mb_per_agent"] > 10
    assert case["cpu_per_sim_world"] > 0 and case["rss_mb_per_sim_world"] > 10
    assert case["plans"] > 0 and 0 <= case["deadline_miss_rate"] <= 1
    assert case["sim_time_s"] > 0 and (tmp_path / "crowd2" / "metrics.json").exists()


def test_proc_sample_of_this_process() -> None:
    before = proc_sample(os.getpid())
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:  # burn CPU in this thread
        pass
    gate = threading.Event()
    t = threading.Thread(target=gate.wait)
    t.start()
    after = proc_sample(os.getpid())
    gate.set()
    t.join()
    assert before is not None and after is not None
    # CPU in clock ticks (10 ms): at least the 0.3 s burnt, give or take a tick
    assert after.cpu_s - before.cpu_s >= 0.3 - 0.02
    # this thread and the gate thread at least (others of the test run may come and go)
    assert after.threads >= 2 and before.threads >= 1
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB
    assert 1.0 < after.rss_mb <= peak_mb + 1.0
    assert after.pss_mb <= after.rss_mb + 1e-9
    assert proc_sample(2**22 + 12345) is None  # no such pid


def test_role_of_children() -> None:
    py = ["/usr/bin/python", "-m", "deploy.cli"]
    assert role_of([*py, "agent", "--id", "r1"]) == "agent"
    assert role_of([*py, "sim", "s.toml"]) == "sim_world"
    assert role_of([*py, "mocap", "--source", "sim"]) == "mocap_bridge"
    assert role_of([*py, "up"]) is None and role_of(["bash"]) is None
