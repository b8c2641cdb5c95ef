"""The fault layer between the simulated sensors and the bus (pure: no I/O).

sim_world captures a scan or a mocap frame at sim time t and hands it here; what comes out of
:meth:`FaultInjector.due` is what the wire delivers, and when: lost, late, twice, out of
order, noisy, with spurious returns, with bodies occluded, swapped or teleported, stamped by a
skewed mocap clock. Faults act on the published stream only: ground truth, physics and
metrics never see them, and the agent gets no hint of them except through its inputs.

All randomness comes from the Generator given at construction, drawn in capture order, so a
seeded lockstep run reproduces exactly with its faults.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from schemas.faults import FaultConfig
from schemas.scenario import Scenario
from sim_world.errors import InvalidInputError

__all__ = ["FaultInjector", "FrameDelivery", "ScanDelivery", "fault_seed"]


@dataclass(frozen=True)
class ScanDelivery:
    """One scan as the wire delivers it. ranges (B,) float32 m, REP-117; stamp s."""

    robot_id: str
    stamp: float
    ranges: np.ndarray


@dataclass(frozen=True)
class FrameDelivery:
    """One mocap frame as the wire delivers it. poses (K, 3) [x m, y m, yaw rad]."""

    stamp: float
    frame_number: int
    names: tuple[str, ...]
    poses: np.ndarray
    occluded: np.ndarray  #: (K,) bool


Delivery = ScanDelivery | FrameDelivery


def fault_seed(scenario: Scenario) -> int:
    """The faults' own stream, so switching faults on leaves the world's draws unchanged."""
    seed = scenario.faults.seed
    return scenario.seed + 104729 if seed is None else seed


class FaultInjector:
    """Applies a :class:`FaultConfig` to captured scans and frames; releases them by sim time.

    ``counts`` tallies what was done (``scan/lost``, ``pose/swapped``, ...) for the run's
    report. Frame stamps never go below 0 (a frame stamped before the mocap clock started is
    lost, as ``pose/before_clock``).
    """

    def __init__(self, config: FaultConfig, range_min: float, range_max: float,
                 rng: np.random.Generator) -> None:
        if not (math.isfinite(range_min) and math.isfinite(range_max)
                and 0.0 <= range_min < range_max):
            raise InvalidInputError(f"need 0 <= range_min < range_max, got {range_min}, "
                                    f"{range_max}")
        self.config = config
        self._range = (float(range_min), float(range_max))
        self._rng = rng
        self._queue: list[tuple[float, int, Delivery]] = []
        self._seq = 0
        self._held: dict[str, Delivery] = {}  # per stream: a message held back (reorder)
        self._burst_until: dict[str, float] = {}
        self._last_capture: dict[str, float] = {}
        self._occluded_until: dict[str, float] = {}
        self.counts: Counter[str] = Counter()

    # -- capture ----------------------------------------------------------------------
    def scan(self, robot_id: str, t: float, ranges: np.ndarray) -> None:
        """A scan captured at sim time ``t`` (s); ranges (B,) m."""
        faults = self.config.scan
        if faults.robots and robot_id not in faults.robots:
            self._schedule(f"scan/{robot_id}", t, ScanDelivery(robot_id, t, ranges))
            return
        rng = self._rng
        if self._in_burst(f"scan/{robot_id}", t, faults.burst_hz, faults.burst_s):
            self.counts["scan/lost_in_burst"] += 1
            return
        if faults.loss and rng.random() < faults.loss:
            self.counts["scan/lost"] += 1
            return
        out = ranges
        if faults.noise_std or faults.spurious:
            out = np.array(ranges, dtype=np.float32)
            returns = np.isfinite(out)
            if faults.noise_std:
                noise = rng.normal(0.0, faults.noise_std, out.shape)
                out[returns] = np.maximum(out[returns] + noise[returns], 0.0)
            if faults.spurious:
                ghost = rng.random(out.shape) < faults.spurious
                out[ghost] = rng.uniform(*self._range, int(np.count_nonzero(ghost)))
                self.counts["scan/spurious_beams"] += int(np.count_nonzero(ghost))
        self._deliver(f"scan/{robot_id}", t, ScanDelivery(robot_id, t, out),
                      faults.delay_s, faults.jitter_s, faults.duplicate, faults.reorder)

    def frame(self, t: float, frame_number: int, names: Sequence[str],
              poses: np.ndarray) -> None:
        """A mocap frame captured at sim time ``t`` (s); poses (K, 3)."""
        faults = self.config.pose
        rng = self._rng
        names = tuple(names)
        poses = np.array(poses, dtype=np.float64).reshape(len(names), 3)
        occluded = np.zeros(len(names), dtype=bool)
        eligible = [i for i, n in enumerate(names) if not faults.bodies or n in faults.bodies]
        if faults.dropout_hz and faults.dropout_s:
            for i in eligible:
                if self._in_burst(f"pose/{names[i]}", t, faults.dropout_hz, faults.dropout_s):
                    occluded[i] = True
                    self.counts["pose/occluded"] += 1
        if faults.swap and len(eligible) >= 2 and rng.random() < faults.swap:
            i, j = rng.choice(eligible, size=2, replace=False)
            poses[[i, j]] = poses[[j, i]]
            self.counts["pose/swapped"] += 1
        if faults.teleport and eligible and rng.random() < faults.teleport:
            i = eligible[int(rng.integers(len(eligible)))]
            heading = rng.uniform(-math.pi, math.pi)
            poses[i, :2] += faults.teleport_m * np.array([math.cos(heading), math.sin(heading)])
            self.counts["pose/teleported"] += 1
        stamp = t + faults.clock_skew_s
        if stamp < 0.0:
            self.counts["pose/before_clock"] += 1
            return
        self._deliver("frame", t, FrameDelivery(stamp, frame_number, names, poses, occluded),
                      faults.delay_s, faults.jitter_s, faults.duplicate, faults.reorder)

    # -- release ----------------------------------------------------------------------
    def due(self, t: float) -> list[Delivery]:
        """Every delivery released at or before sim time ``t``, in wire order."""
        out: list[Delivery] = []
        while self._queue and self._queue[0][0] <= t + 1e-9:
            out.append(heapq.heappop(self._queue)[2])
        return out

    @property
    def pending(self) -> int:
        return len(self._queue) + len(self._held)

    # -- helpers ----------------------------------------------------------------------
    def _in_burst(self, stream: str, t: float, rate_hz: float, length_s: float) -> bool:
        """Poisson bursts: True while a burst of ``length_s`` started since is running."""
        if not (rate_hz and length_s):
            return False
        last = self._last_capture.get(stream)
        self._last_capture[stream] = t
        if t < self._burst_until.get(stream, -math.inf):
            return True
        elapsed = 0.0 if last is None else t - last
        if elapsed > 0.0 and self._rng.random() < -math.expm1(-rate_hz * elapsed):
            self._burst_until[stream] = t + length_s
            return True
        return False

    def _deliver(self, stream: str, t: float, item: Delivery, delay_s: float, jitter_s: float,
                 duplicate: float, reorder: float) -> None:
        rng = self._rng
        release = t + delay_s + (rng.uniform(0.0, jitter_s) if jitter_s else 0.0)
        if delay_s or jitter_s:
            self.counts[f"{_kind(stream)}/delayed"] += 1
        held = self._held.pop(stream, None)
        if held is None and reorder and rng.random() < reorder:
            self._held[stream] = item  # goes out right after the next one of its stream
            self.counts[f"{_kind(stream)}/reordered"] += 1
            return
        self._push(release, item)
        if held is not None:
            self._push(release, held)
        if duplicate and rng.random() < duplicate:
            self._push(release, replace(item))
            self.counts[f"{_kind(stream)}/duplicated"] += 1

    def _schedule(self, stream: str, t: float, item: Delivery) -> None:
        held = self._held.pop(stream, None)
        self._push(t, item)
        if held is not None:
            self._push(t, held)

    def _push(self, release: float, item: Delivery) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (release, self._seq, item))


def _kind(stream: str) -> str:
    return "scan" if stream.startswith("scan/") else "pose"
