"""The crowded scan sequence: deterministic, crowded, and faithful to the run it recorded."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from deploy.bench.scan_sequence import (
    CROWDED,
    ScanSequence,
    SequenceSpec,
    build_sequence,
    close_answer,
    replay,
    same_answer,
    time_per_scan,
)
from schemas.messages import LaserScan, Pose2D

#: m: swap16's walls are at +-3.5 m; a return this close is another body, never a wall,
#: from anywhere within 2.5 m of the centre
_CLOSE_M = 0.8


@pytest.fixture(scope="module")
def sequence() -> ScanSequence:
    return build_sequence(CROWDED)


def test_same_spec_gives_the_same_bytes(sequence: ScanSequence) -> None:
    again = build_sequence(CROWDED)
    assert again.to_bytes() == sequence.to_bytes()
    assert again.sha256() == sequence.sha256()
    assert len(sequence.to_bytes()) > 100_000  # real scans, not an empty recording
    # the seed is used (it draws the LiDAR phases), not ignored
    other = build_sequence(dataclasses.replace(CROWDED, seed=CROWDED.seed + 1))
    assert other.to_bytes() != sequence.to_bytes()


def test_streams_start_at_zero_and_hold_the_window(sequence: ScanSequence) -> None:
    start_s, end_s = CROWDED.window_s
    assert [s.robot_id for s in sequence.streams] == list(CROWDED.robots)
    for stream in sequence.streams:
        stamps = [e.msg.stamp for e in stream.events]
        assert stamps[0] == 0.0  # from the first message: a fresh runtime replays it all
        assert stamps == sorted(stamps)
        assert all(s < start_s for s in stamps[:stream.window_start])
        assert all(start_s <= s < end_s for s in stamps[stream.window_start:])
        scans = stream.window_scans()
        assert len(scans) == 15  # 3 s at 5 Hz
        # lockstep order: every scan comes right after the pose at its stamp
        for i, e in enumerate(stream.events):
            if isinstance(e.msg, LaserScan):
                before = stream.events[i - 1].msg
                assert isinstance(before, Pose2D) and before.stamp == e.msg.stamp
    assert sequence.window_scans() == 60


def test_window_is_crowded(sequence: ScanSequence) -> None:
    scans = [e for s in sequence.streams for e in s.window_scans()]
    moving = [e.plan.n_moving for e in scans if e.plan is not None]
    assert len(moving) == len(scans)
    assert min(moving) >= 10  # a tracked moving neighbour in every scan
    for e in scans:
        assert e.plan is not None and np.hypot(e.plan.pose_x, e.plan.pose_y) < 2.5
        ranges = np.asarray(e.msg.ranges)
        # several neighbours about: many beams end on a body within _CLOSE_M
        assert np.count_nonzero(ranges < _CLOSE_M) >= 20


def test_replay_through_a_fresh_runtime_gives_the_run_s_answers(sequence: ScanSequence) -> None:
    for stream in sequence.streams:
        answers = replay(stream)
        assert len(answers) == len(stream.events)
        assert all(same_answer(e, a) for e, a in zip(stream.events, answers, strict=True))
        planned = [a[1] for e, a in zip(stream.events, answers, strict=True)
                   if isinstance(e.msg, LaserScan)]
        # 360 beams and the goal bearing, plus any direction a turn left unsensed
        assert all(p is not None and p.D.size >= 361 for p in planned[-15:])


def test_replay_check_notices_a_missing_message(sequence: ScanSequence) -> None:
    stream = sequence.streams[0]
    first_scan = next(i for i, e in enumerate(stream.events) if isinstance(e.msg, LaserScan)
                      and e.msg.stamp > 1.0)
    cut = dataclasses.replace(stream, events=stream.events[:first_scan]
                              + stream.events[first_scan + 1:], window_start=0)
    answers = replay(cut)
    assert not all(same_answer(e, a) for e, a in zip(cut.events, answers, strict=True))


def test_time_per_scan_times_every_window_scan_and_checks_it(sequence: ScanSequence) -> None:
    ms = time_per_scan(sequence, passes=2)
    assert ms.shape == (2 * sequence.window_scans(),)
    assert np.all(np.isfinite(ms)) and np.all(ms > 0)
    stream = sequence.streams[1]
    i, j = [k for k, e in enumerate(stream.events)
            if k >= stream.window_start and isinstance(e.msg, LaserScan)][:2]
    events = list(stream.events)
    # a window scan's recorded plan swapped for the next one's: the replay must notice
    events[i] = dataclasses.replace(events[i], plan=events[j].plan)
    bad = dataclasses.replace(sequence, streams=(dataclasses.replace(stream,
                                                                     events=tuple(events)),))
    with pytest.raises(RuntimeError, match="diverged"):
        time_per_scan(bad, passes=1)
    with pytest.raises(ValueError):
        time_per_scan(sequence, passes=0)


def test_bad_spec_is_refused_before_running() -> None:
    with pytest.raises(ValueError, match="r99"):
        build_sequence(dataclasses.replace(CROWDED, robots=("r1", "r99")))
    with pytest.raises(ValueError, match="window"):
        build_sequence(SequenceSpec("swap16", 1, ("r1",), (5.0, 5.0)))


def test_close_answer_forgives_last_bits_and_nothing_more(sequence: ScanSequence) -> None:
    """The run's own answers are close; the same with v one ulp off too (valgrind's rounding);
    v off by 1e-6 relative, or a plan where none was, is not."""
    stream = sequence.streams[0]
    event = next(e for e in stream.events if e.cmd is not None and e.cmd.v != 0.0)
    assert close_answer(event, (event.cmd, event.plan))
    ulp = event.cmd.model_copy(update={"v": float(np.nextafter(event.cmd.v, 1.0))})
    assert close_answer(event, (ulp, event.plan)) and not same_answer(event, (ulp, event.plan))
    off = event.cmd.model_copy(update={"v": event.cmd.v * (1.0 + 1e-6)})
    assert not close_answer(event, (off, event.plan))
    planned = next(e for e in stream.events if e.plan is not None)
    assert not close_answer(event, (event.cmd, planned.plan))
