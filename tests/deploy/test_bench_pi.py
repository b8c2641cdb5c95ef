"""bench pi's arithmetic (windows of counted instructions -> per pose, per scan, per second)
and its feed (the crowded sequence to an agent process), without valgrind: cheap enough for
every test run."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.bench.pi import (
    PI_ASSUMPTIONS,
    Window,
    agent_session,
    pi_share,
    pi_stream,
    replay_to_agent,
    summarise,
)
from deploy.bench.scan_sequence import CROWDED, build_sequence
from schemas.messages import LaserScan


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


@pytest.mark.integration
def test_feed_gives_an_agent_process_the_crowded_run_and_gets_the_run_s_answers(tmp_path):
    # bench pi's feed and agent command line, without valgrind: the process must answer the
    # recorded poses and crowded scans exactly as the run's runtime did (same work)
    sequence = build_sequence(CROWDED)
    stream = pi_stream(sequence)
    busiest = max(np.median([e.plan.n_moving for e in s.window_scans()])
                  for s in sequence.streams)
    assert np.median([e.plan.n_moving for e in stream.window_scans()]) == busiest
    with agent_session(stream, tmp_path) as (pid, feed):
        assert pid > 0
        matched, compared = replay_to_agent(feed, stream.events)
    scans = sum(isinstance(e.msg, LaserScan) for e in stream.events)
    assert (feed.commands, feed.plans) == (len(stream.events) - scans, scans)
    assert compared == len(stream.events)
    assert matched == compared
