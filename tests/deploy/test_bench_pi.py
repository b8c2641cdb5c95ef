"""bench pi's arithmetic: windows of counted instructions -> per pose, per scan, per second."""

from __future__ import annotations

import pytest

from deploy.bench_pi import PI_ASSUMPTIONS, Window, pi_share, summarise


def test_per_message_costs_come_out_of_the_three_windows():
    idle_rate, pose, scan = 2.0e6, 0.15e6, 8.0e6  # what the synthetic agent costs
    idle = Window("idle", 20.0, 0, 0, 0, 0, int(idle_rate * 20.0))
    poses = Window("poses", 40.0, 400, 0, 400, 0, int(idle_rate * 40.0 + 400 * pose))
    both = Window("poses+scans", 41.0, 400, 20, 400, 20,
                  int(idle_rate * 41.0 + 400 * pose + 20 * scan))
    s = summarise([idle, poses, both])
    assert s["idle_instructions_per_s"] == pytest.approx(idle_rate)
    assert s["instructions_per_pose"] == pytest.approx(pose)
    assert s["instructions_per_scan"] == pytest.approx(scan)
    assert s["instructions_per_s_at_5hz_100hz"] == pytest.approx(idle_rate + 100 * pose + 5 * scan)


def test_pi_share_spans_the_stated_assumptions():
    best, worst = pi_share(60e6)
    a = PI_ASSUMPTIONS
    assert best == pytest.approx(60e6 * a["insn_ratio"][0] / (a["ipc"][1] * a["clock_hz"]))
    assert worst == pytest.approx(60e6 * a["insn_ratio"][1] / (a["ipc"][0] * a["clock_hz"]))
    assert best < worst
