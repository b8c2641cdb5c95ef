"""End to end, from sim_world's side: was each published scan answered in time?

Pure bookkeeping (no zenoh, no clock of its own): the node reports every scan it publishes
and every robot command it takes from the bus, with sim times; this module decides, per
scan, what became of it, and hands each decided scan to a sink (the node streams them to
``scan_answers.csv``, so a long run does not grow in memory).

A *trial* is a scan published for a robot whose agent's liveliness token was alive at that
moment and that had not reached its goal yet (``patrol`` runs: never "reached"; the node
decides both). The same (robot, stamp) published again (a duplicated scan) is the same scan,
not a second trial; an older stamp published after a newer one (a reordered or late scan)
is a trial of its own.

A command *answers* a scan when its ``plan_stamp`` equals the scan's stamp exactly (the
agent copies the scan's stamp, a float64 on the wire both ways): it was made on the plan
of that scan. Every command decoded on a robot's ``cmd_vel`` key counts, whatever the gate
does with it next (lockstep's filter by pose, e-stops, range checks): it reached the sim.
Its arrival time is the sim time at which sim_world took it from the bus, ``world.t``
then: the instant from which it drives the robot (real time: sim time tracks the wall clock
in steps of one physics period, so a latency is resolved to one step, and while sim_world
lags the wall clock its latencies are sim time, not wall time; lockstep: the frame after
the scan's). Outcomes of a trial, with ``period_s`` = 1 / scan rate:

* ``on_time``: the first command answering it arrived within ``period_s`` of its stamp;
* ``late``: the first one arrived later;
* ``superseded``: none arrived before a command on the plan of a newer scan of that robot.
  Final: one robot's commands arrive in the order its agent sent them (one key, FIFO) and an
  agent plans its scans in stamp order, so none on this scan's plan can follow. This is a
  scan overwritten in the agent's newest-only inbox, refused, answered "holding" for want of
  a pose, or a command overwritten in sim_world's own newest-only inbox before it was taken;
* ``unanswered``: none at all, for :data:`HORIZON_S` of sim time after its stamp or until
  the run ended (an agent that died or went silent).

Scans that are not trials are decided at once: ``not_live``, ``arrived``; a trial still open
when the run ends whose deadline (stamp + period) lies after the end is ``unjudged`` (it
was never given its full period), not a miss. Every outcome but ``on_time`` among trials is
a miss.

Files: ``scan_answers.csv`` in the run folder has one row per published scan (columns
:data:`CSV_HEADER`; rows in the order decided, floats exact), for a bench to window
(:func:`summarize`); ``metrics.json`` has the whole run (no warm-up) under ``scan_answers``
(:meth:`ScanAnswers.summary`, with the run's end ``end_s``).
"""

from __future__ import annotations

import bisect
import csv
import math
from array import array
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal, cast, get_args

import numpy as np

__all__ = [
    "CSV_HEADER",
    "HORIZON_S",
    "MISS_OUTCOMES",
    "TRIAL_OUTCOMES",
    "Outcome",
    "ScanAnswers",
    "ScanOutcome",
    "csv_line",
    "read_outcomes",
    "summarize",
]

Outcome = Literal["on_time", "late", "superseded", "unanswered", "unjudged", "not_live",
                  "arrived"]

#: outcomes of trials: a scan that counts, judged over its whole period
TRIAL_OUTCOMES: Final = frozenset({"on_time", "late", "superseded", "unanswered"})
#: trials that were not answered in time
MISS_OUTCOMES: Final = TRIAL_OUTCOMES - {"on_time"}
#: s of sim time a trial waits for its first answer before it is decided ``unanswered``
#: (bounds what a silent agent's robot keeps open: 50 scans at 5 Hz)
HORIZON_S: Final = 10.0
#: s: sim times are sums of physics steps (``step_index * dt``): an answer exactly one
#: period after the scan is on time despite the last bit
_EPS_S: Final = 1e-9

#: the columns of scan_answers.csv: robot, scan stamp (s), scan period (s), sim time the
#: first answer was taken (s, empty when none), outcome
CSV_HEADER: Final = "robot,stamp,period_s,answered_t,outcome\n"


@dataclass(frozen=True)
class ScanOutcome:
    """What became of one published scan (times in s of sim time)."""

    robot_id: str
    stamp: float
    period_s: float
    answered_t: float | None
    outcome: Outcome

    @property
    def latency_s(self) -> float | None:
        """First answer's arrival minus the scan's stamp (s); None when never answered."""
        return None if self.answered_t is None else self.answered_t - self.stamp


def csv_line(row: ScanOutcome) -> str:
    """One line of scan_answers.csv; floats as ``repr`` (exact, so stamps match back)."""
    answered = "" if row.answered_t is None else repr(row.answered_t)
    return f"{row.robot_id},{row.stamp!r},{row.period_s!r},{answered},{row.outcome}\n"


def read_outcomes(path: Path) -> list[ScanOutcome]:
    """The rows of a scan_answers.csv (in the order they were decided, not by stamp)."""
    valid = set(get_args(Outcome))
    out: list[ScanOutcome] = []
    with path.open(newline="") as f:
        for rec in csv.DictReader(f):
            outcome = rec["outcome"]
            if outcome not in valid:
                raise ValueError(f"{path}: unknown outcome {outcome!r}")
            answered = rec["answered_t"]
            out.append(ScanOutcome(rec["robot"], float(rec["stamp"]), float(rec["period_s"]),
                                   float(answered) if answered else None,
                                   cast(Outcome, outcome)))  # checked above
    return out


def summarize(rows: Iterable[ScanOutcome], start_s: float = 0.0,
              end_s: float = math.inf) -> dict[str, float | int]:
    """Counts and end-to-end latency of the trials stamped in [start_s, end_s - period].

    A trial counts only when its whole period lies in the window, whatever its outcome, so
    the window does not favour answered scans. ``published`` counts every scan stamped in
    [start_s, end_s - period], trials or not; ``miss_rate`` = 1 - on_time / trials (NaN
    without trials); latencies (ms) are over the trials that were answered, in time or late.
    """
    counts = dict.fromkeys(get_args(Outcome), 0)
    latencies: list[float] = []
    published = 0
    for row in rows:
        if row.stamp < start_s or row.stamp + row.period_s > end_s + _EPS_S:
            continue
        published += 1
        counts[row.outcome] += 1
        if row.outcome in TRIAL_OUTCOMES and row.answered_t is not None:
            latencies.append((row.answered_t - row.stamp) * 1e3)
    trials = sum(counts[o] for o in TRIAL_OUTCOMES)
    lat = np.asarray(latencies, dtype=np.float64)
    return {
        "published": published, "trials": trials, **counts,
        "missed": trials - counts["on_time"],
        "miss_rate": 1.0 - counts["on_time"] / trials if trials else math.nan,
        "latency_ms_median": float(np.median(lat)) if lat.size else math.nan,
        "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else math.nan,
    }


class ScanAnswers:
    """Scans published and commands taken, in sim time; each scan decided once, to ``sink``.

    Per robot, the open trials are a short list sorted by stamp (usually none or one: the
    first answer decides a trial), so a command costs a dictionary look-up on the common
    path (a command on a plan already decided).
    """

    def __init__(self, sink: Callable[[ScanOutcome], None] | None = None,
                 horizon_s: float = HORIZON_S) -> None:
        if not 0.0 < horizon_s < math.inf:
            raise ValueError(f"horizon_s must be a finite number > 0, got {horizon_s}")
        self._sink = sink
        self._horizon_s = horizon_s
        self._open: dict[str, list[float]] = {}       # robot -> open trial stamps, sorted
        self._period: dict[tuple[str, float], float] = {}  # open trial -> its period (s)
        # robot -> stamps published within the horizon (duplicates are not new trials)
        self._recent: dict[str, dict[float, None]] = {}
        self.counts: dict[str, int] = dict.fromkeys(get_args(Outcome), 0)
        self._latency_ms = array("d")  # answered trials; 8 bytes each, for long runs
        self.end_s: float | None = None

    def published(self, robot_id: str, stamp: float, period_s: float, *, live: bool,
                  arrived: bool) -> None:
        """A scan of ``robot_id`` stamped ``stamp`` (s) went out; ``period_s`` its robot's
        scan period; ``live``/``arrived``: the robot's agent alive, the robot at its goal."""
        if not 0.0 < period_s < math.inf:
            raise ValueError(f"period_s must be a finite number > 0, got {period_s}")
        self._expire(robot_id, stamp)
        recent = self._recent.setdefault(robot_id, {})
        if stamp in recent:
            return  # the same scan again
        recent[stamp] = None
        if not live or arrived:
            self._decide(ScanOutcome(robot_id, stamp, period_s, None,
                                     "arrived" if live else "not_live"))
            return
        bisect.insort(self._open.setdefault(robot_id, []), stamp)
        self._period[(robot_id, stamp)] = period_s

    def command(self, robot_id: str, plan_stamp: float | None, t: float) -> None:
        """A command of ``robot_id`` on the plan of the scan ``plan_stamp`` (None: on no
        plan) was taken from the bus at sim time ``t`` (s)."""
        stamps = self._open.get(robot_id)
        if not stamps or plan_stamp is None:
            return
        i = bisect.bisect_left(stamps, plan_stamp)
        for stamp in stamps[:i]:  # older than the plan being executed: never answered
            self._decide(self._closed(robot_id, stamp, None, "superseded"))
        if i < len(stamps) and stamps[i] == plan_stamp:
            period = self._period[(robot_id, plan_stamp)]
            late = t - plan_stamp > period + _EPS_S
            self._decide(self._closed(robot_id, plan_stamp, t, "late" if late else "on_time"))
            i += 1
        del stamps[:i]

    def close(self, end_s: float) -> None:
        """The run ended at sim time ``end_s`` (s): decide every trial still open."""
        self.end_s = end_s
        for robot_id, stamps in self._open.items():
            for stamp in stamps:
                unjudged = stamp + self._period[(robot_id, stamp)] > end_s + _EPS_S
                self._decide(self._closed(robot_id, stamp, None,
                                          "unjudged" if unjudged else "unanswered"))
            stamps.clear()

    def summary(self) -> dict[str, object]:
        """The whole run in metrics.json: counts by outcome, trials, misses, miss rate and
        latency (ms) of the answered trials; ``end_s`` once closed. A bench windows
        scan_answers.csv itself (:func:`summarize`)."""
        trials = sum(self.counts[o] for o in TRIAL_OUTCOMES)
        lat = np.frombuffer(self._latency_ms, dtype=np.float64)
        on_time = self.counts["on_time"]

        def ms(q: float) -> float | None:  # JSON has no NaN
            return float(np.percentile(lat, q)) if lat.size else None

        return {
            "published": sum(self.counts.values()), "trials": trials, **self.counts,
            "missed": trials - on_time,
            "miss_rate": 1.0 - on_time / trials if trials else None,
            "latency_ms_median": ms(50), "latency_ms_p99": ms(99),
            "horizon_s": self._horizon_s, "end_s": self.end_s,
        }

    # -- helpers ------------------------------------------------------------------------
    def _closed(self, robot_id: str, stamp: float, answered_t: float | None,
                outcome: Outcome) -> ScanOutcome:
        period = self._period.pop((robot_id, stamp))
        return ScanOutcome(robot_id, stamp, period, answered_t, outcome)

    def _decide(self, row: ScanOutcome) -> None:
        self.counts[row.outcome] += 1
        if row.outcome in TRIAL_OUTCOMES and row.answered_t is not None:
            self._latency_ms.append((row.answered_t - row.stamp) * 1e3)
        if self._sink is not None:
            self._sink(row)

    def _expire(self, robot_id: str, now: float) -> None:
        """Decide the robot's trials older than the horizon at sim time ``now`` (s)."""
        stamps = self._open.get(robot_id)
        cutoff = now - self._horizon_s
        if stamps:
            n = bisect.bisect_left(stamps, cutoff)
            for stamp in stamps[:n]:
                self._decide(self._closed(robot_id, stamp, None, "unanswered"))
            del stamps[:n]
        recent = self._recent.get(robot_id)
        while recent:  # in publishing order, so nearly by stamp: the old ones come first
            first = next(iter(recent))
            if first >= cutoff:
                break
            del recent[first]
