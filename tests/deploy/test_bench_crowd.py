"""insetnav bench crowd: a 2-agent real-time run of a few seconds (JSON shape, the end-to-end
counts add up), and the /proc readers against what this process knows about itself."""

from __future__ import annotations

import json
import math
import os
import resource
import threading
import time

import pytest

from deploy.bench.common import proc_sample, role_of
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
    # end to end, from sim_world's scan_answers.csv: every trial is in time, late or never
    published = case["scans_published"]
    assert (tmp_path / "crowd2" / "scan_answers.csv").exists()
    assert published == (case["scans_answered_in_time"] + case["scans_answered_late"]
                         + case["scans_unanswered"])
    assert 0 <= case["scans_superseded"] <= case["scans_unanswered"]
    assert case["scans_excluded"] >= 0 and published > 0
    assert case["end_to_end_miss_rate"] == pytest.approx(
        1 - case["scans_answered_in_time"] / published)
    # the real agents' commands carry the plan's scan: some scans were answered
    assert case["scans_answered_in_time"] + case["scans_answered_late"] > 0
    assert 0 < case["end_to_end_latency_ms_median"] <= case["end_to_end_latency_ms_p99"]
    assert list(case)[:2] == ["agents", "scans_published"]  # end to end first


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


def test_end_to_end_counts_window_the_run_folder(tmp_path) -> None:
    from deploy.bench.crowd import _end_to_end
    from sim_world.monitor.scan_answers import CSV_HEADER, ScanOutcome, csv_line

    rows = [
        ScanOutcome("r1", 1.0, 0.2, 1.05, "on_time"),     # in the warm-up: left out
        ScanOutcome("r1", 5.0, 0.2, 5.05, "on_time"),
        ScanOutcome("r1", 5.2, 0.2, 5.6, "late"),
        ScanOutcome("r2", 5.0, 0.2, None, "superseded"),
        ScanOutcome("r2", 5.2, 0.2, None, "unanswered"),
        ScanOutcome("r3", 5.0, 0.2, None, "not_live"),
        ScanOutcome("r1", 9.9, 0.2, 9.92, "on_time"),     # its period ends after the run
    ]
    (tmp_path / "scan_answers.csv").write_text(CSV_HEADER + "".join(map(csv_line, rows)))
    e2e = _end_to_end(tmp_path, {"scan_answers": {"end_s": 10.0}}, warmup_s=5.0)
    assert (e2e["scans_published"], e2e["scans_answered_in_time"], e2e["scans_answered_late"],
            e2e["scans_unanswered"], e2e["scans_superseded"], e2e["scans_excluded"]) == (
        4, 1, 1, 2, 1, 1)
    assert e2e["end_to_end_miss_rate"] == pytest.approx(0.75)
    assert e2e["end_to_end_latency_ms_median"] == pytest.approx(225.0)  # of 50 and 400 ms
    none = _end_to_end(tmp_path / "missing", {}, warmup_s=5.0)
    assert none["scans_published"] == 0 and math.isnan(none["end_to_end_miss_rate"])
