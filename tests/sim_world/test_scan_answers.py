"""The end-to-end scan classifier on hand-built histories, the CSV and the windowed summary."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_world.monitor.scan_answers import (
    CSV_HEADER,
    ScanAnswers,
    ScanOutcome,
    csv_line,
    read_outcomes,
    summarize,
)

P = 0.2  # s, a 5 Hz LiDAR


def run(events: list[tuple], end_s: float = 100.0) -> dict[tuple[str, float], ScanOutcome]:
    """Feed ("scan", robot, stamp[, live, arrived]) and ("cmd", robot, plan_stamp, t)
    events in order; the decided scans by (robot, stamp)."""
    rows: list[ScanOutcome] = []
    answers = ScanAnswers(sink=rows.append)
    for ev in events:
        if ev[0] == "scan":
            live, arrived = (ev[3], ev[4]) if len(ev) > 3 else (True, False)
            answers.published(ev[1], ev[2], P, live=live, arrived=arrived)
        else:
            answers.command(ev[1], ev[2], ev[3])
    answers.close(end_s)
    out = {(r.robot_id, r.stamp): r for r in rows}
    assert len(out) == len(rows), "a scan decided twice"
    return out


def test_answered_in_time() -> None:
    rows = run([("scan", "r1", 1.0), ("cmd", "r1", None, 1.02), ("cmd", "r1", 1.0, 1.05),
                ("cmd", "r1", 1.0, 1.06)])
    row = rows[("r1", 1.0)]
    assert row.outcome == "on_time" and row.answered_t == 1.05  # the first answer counts
    assert row.latency_s == pytest.approx(0.05)


def test_an_answer_exactly_one_period_after_is_on_time_and_later_is_late() -> None:
    rows = run([("scan", "r1", 1.0), ("cmd", "r1", 1.0, 1.0 + P),
                ("scan", "r1", 1.2), ("cmd", "r1", 1.2, 1.2 + P + 0.01)])
    assert rows[("r1", 1.0)].outcome == "on_time"
    late = rows[("r1", 1.2)]
    assert late.outcome == "late" and late.answered_t == pytest.approx(1.41)


def test_never_answered_is_unanswered() -> None:
    rows = run([("scan", "r1", 1.0), ("cmd", "r1", None, 1.1), ("cmd", "r1", None, 1.5)],
               end_s=3.0)
    assert rows[("r1", 1.0)].outcome == "unanswered"
    assert rows[("r1", 1.0)].answered_t is None


def test_a_command_on_an_older_scans_plan_does_not_answer_a_newer_scan() -> None:
    rows = run([("scan", "r1", 1.0), ("cmd", "r1", 1.0, 1.05),
                ("scan", "r1", 1.2), ("cmd", "r1", 1.0, 1.25), ("cmd", "r1", 1.0, 1.35)],
               end_s=5.0)
    assert rows[("r1", 1.0)].outcome == "on_time"
    assert rows[("r1", 1.2)].outcome == "unanswered"


def test_an_overwritten_scan_is_superseded_by_the_newer_plan_and_a_miss() -> None:
    """The agent's inbox kept only the newest scan: 1.2 was never planned, 1.4 was."""
    rows = run([("scan", "r1", 1.0), ("cmd", "r1", 1.0, 1.1),
                ("scan", "r1", 1.2), ("scan", "r1", 1.4),
                ("cmd", "r1", 1.4, 1.45),
                ("cmd", "r1", 1.2, 1.46)])  # cannot happen in order; must not revive 1.2
    assert rows[("r1", 1.2)].outcome == "superseded"
    assert rows[("r1", 1.2)].answered_t is None
    assert rows[("r1", 1.4)].outcome == "on_time"


def test_robots_are_counted_apart() -> None:
    rows = run([("scan", "r1", 1.0), ("scan", "r2", 1.0), ("cmd", "r2", 1.0, 1.05)],
               end_s=3.0)
    assert rows[("r2", 1.0)].outcome == "on_time"
    assert rows[("r1", 1.0)].outcome == "unanswered"


def test_scans_of_robots_not_live_or_home_are_no_trials() -> None:
    rows = run([("scan", "r1", 1.0, False, False), ("scan", "r2", 1.0, True, True),
                ("cmd", "r1", 1.0, 1.05), ("cmd", "r2", 1.0, 1.05)])
    assert rows[("r1", 1.0)].outcome == "not_live"
    assert rows[("r2", 1.0)].outcome == "arrived"


def test_a_duplicated_scan_is_one_trial_and_a_reordered_one_is_its_own() -> None:
    rows: list[ScanOutcome] = []
    answers = ScanAnswers(sink=rows.append)
    answers.published("r1", 1.0, P, live=True, arrived=False)
    answers.command("r1", 1.0, 1.05)
    answers.published("r1", 1.0, P, live=True, arrived=False)  # the wire duplicated it
    answers.published("r1", 1.4, P, live=True, arrived=False)
    answers.published("r1", 1.2, P, live=True, arrived=False)  # overtaken: arrives last
    answers.command("r1", 1.4, 1.45)
    answers.close(10.0)
    assert [(r.stamp, r.outcome) for r in rows] == [
        (1.0, "on_time"), (1.2, "superseded"), (1.4, "on_time")]


def test_the_run_ending_before_the_deadline_leaves_a_scan_unjudged() -> None:
    rows = run([("scan", "r1", 9.9), ("scan", "r1", 9.5), ("cmd", "r1", None, 9.95)],
               end_s=10.0)
    assert rows[("r1", 9.9)].outcome == "unjudged"     # 9.9 + 0.2 > 10
    assert rows[("r1", 9.5)].outcome == "unanswered"   # had its whole period


def test_a_silent_agents_scans_are_decided_after_the_horizon() -> None:
    rows: list[ScanOutcome] = []
    answers = ScanAnswers(sink=rows.append, horizon_s=1.0)
    for k in range(20):  # 4 s of scans, never answered
        answers.published("r1", round(k * P, 6), P, live=True, arrived=False)
    # decided when a scan 1 s newer went out: stamps 0 .. 2.6 (< 3.8 - 1.0)
    assert [r.stamp for r in rows] == [round(k * P, 6) for k in range(14)]
    assert {r.outcome for r in rows} == {"unanswered"}
    answers.command("r1", 3.8, 3.85)  # the agent is back: the open ones are superseded
    assert [r.outcome for r in rows[14:]] == ["superseded"] * 5 + ["on_time"]


def test_summary_counts_and_latencies() -> None:
    answers = ScanAnswers()
    for k, delay in enumerate((0.05, 0.1, 0.3, None)):
        stamp = 1.0 + k * P
        answers.published("r1", stamp, P, live=True, arrived=False)
        if delay is not None:
            answers.command("r1", stamp, stamp + delay)
    answers.published("r2", 1.0, P, live=False, arrived=False)
    answers.close(10.0)
    s = answers.summary()
    assert (s["published"], s["trials"], s["on_time"], s["late"]) == (5, 4, 2, 1)
    assert (s["unanswered"], s["not_live"], s["missed"]) == (1, 1, 2)
    assert s["miss_rate"] == pytest.approx(0.5)
    assert s["latency_ms_median"] == pytest.approx(100.0)  # of 50, 100, 300 ms
    assert s["end_s"] == 10.0


def test_csv_round_trip_and_windowed_summary(tmp_path: Path) -> None:
    rows = [
        ScanOutcome("r1", 0.5, P, 0.55, "on_time"),      # before the warm-up: left out
        ScanOutcome("r1", 5.0, P, 5.05, "on_time"),
        ScanOutcome("r1", 5.2, P, 5.9, "late"),
        ScanOutcome("r2", 5.1, P, None, "superseded"),
        ScanOutcome("r2", 5.3, P, None, "not_live"),     # published, not a trial
        ScanOutcome("r1", 9.9, P, 9.95, "on_time"),      # deadline after the end: left out
    ]
    path = tmp_path / "scan_answers.csv"
    path.write_text(CSV_HEADER + "".join(csv_line(r) for r in rows))
    back = read_outcomes(path)
    assert back == rows  # floats written exactly
    s = summarize(back, start_s=5.0, end_s=10.0)
    assert (s["published"], s["trials"], s["on_time"], s["missed"]) == (4, 3, 1, 2)
    assert s["miss_rate"] == pytest.approx(2 / 3)
    assert s["latency_ms_median"] == pytest.approx(375.0)  # of 50 and 700 ms
    empty = summarize([], 0.0, 1.0)
    assert empty["trials"] == 0 and math.isnan(empty["miss_rate"])


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        ScanAnswers(horizon_s=0.0)
    with pytest.raises(ValueError):
        ScanAnswers().published("r1", 1.0, math.inf, live=True, arrived=False)
    path = tmp_path / "bad.csv"
    path.write_text(CSV_HEADER + "r1,1.0,0.2,,maybe\n")
    with pytest.raises(ValueError, match="maybe"):
        read_outcomes(path)
