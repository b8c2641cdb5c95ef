"""What sim_world's sensors put on the wire, and when: one schedule for both lockstep runners.

``insetnav sim`` (:mod:`sim_world.node`) and the in-process runner
(:mod:`deploy.run.offline`) both step a :class:`~sim_world.world.World` and hand its mocap
frames and scans to the agents; they differ only in how a delivery travels (zenoh, or a
direct call). What they share is here, so the two cannot drift:

* a mocap frame is captured every ``frame_every`` physics steps (``physics_hz`` over the
  mocap rate: ``lockstep_mocap_hz`` in lockstep, ``mocap_hz`` in real time);
* in lockstep a due scan waits for the next frame (at most one mocap period), so every
  agent has the pose at its scan's stamp exactly and no step costs an extra round trip;
* every capture goes through the fault layer (:class:`~sim_world.inject.FaultInjector`)
  when the scenario has faults, else straight out, in capture order.

Which answers each delivery makes certain is :class:`sim_world.ledger.AnswerLedger`'s.
Pure: no clock, no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from schemas.scenario import Scenario
from sim_world.build import lidar_spec
from sim_world.inject import Delivery, FaultInjector, FrameDelivery, ScanDelivery, fault_seed

__all__ = ["SensorWire"]


class SensorWire:
    """The frames and scans captured from the world, released to the agents' side."""

    def __init__(self, frame_every: int, injector: FaultInjector | None) -> None:
        if frame_every < 1:
            raise ValueError(f"frame_every must be >= 1, got {frame_every}")
        self.frame_every = frame_every
        self.injector = injector
        self.frame_number = 0  # frames captured so far
        self._pending_scans: list[str] = []
        self._outbox: list[Delivery] = []

    @classmethod
    def for_scenario(cls, scenario: Scenario, lockstep: bool) -> SensorWire:
        """The scenario's mocap rate and fault layer (seeded by :func:`fault_seed`)."""
        sim = scenario.sim
        frame_every = max(1, round(sim.physics_hz
                                   / (sim.lockstep_mocap_hz if lockstep else sim.mocap_hz)))
        injector = None
        if scenario.faults.active():
            spec = lidar_spec(scenario)
            injector = FaultInjector(scenario.faults, spec.range_min, spec.range_max,
                                     np.random.default_rng(fault_seed(scenario)))
        return cls(frame_every, injector)

    def frame_due(self, step_index: int) -> bool:
        return step_index % self.frame_every == 0

    def lockstep_scans(self, step_index: int, due_scans: Iterable[str]) -> list[str]:
        """Lockstep: the robots whose scans go out at this step, with its frame (none on a
        step without one: they wait)."""
        self._pending_scans.extend(r for r in due_scans if r not in self._pending_scans)
        if not self.frame_due(step_index):
            return []
        scans, self._pending_scans = self._pending_scans, []
        return scans

    def capture_frame(self, t: float, ids: Sequence[str], poses: np.ndarray) -> None:
        """The mocap system sees every body at ``t`` (poses (K, 3): x m, y m, yaw rad)."""
        self.frame_number += 1
        if self.injector is not None:
            self.injector.frame(t, self.frame_number, ids, poses)
        else:
            self._outbox.append(FrameDelivery(t, self.frame_number, ids, poses,
                                              np.zeros(len(ids), bool)))

    def capture_scans(self, t: float, ids: Sequence[str], rows: Iterable[np.ndarray]) -> None:
        """The scans of robots ``ids`` at ``t``, one (B,) range row (m) each."""
        for rid, row in zip(ids, rows, strict=True):
            if self.injector is not None:
                self.injector.scan(rid, t, row)
            else:
                self._outbox.append(ScanDelivery(rid, t, row))

    def released(self, t: float) -> list[Delivery]:
        """What reaches the agents' side at ``t``: captures in order, then what the fault
        layer releases now."""
        out, self._outbox = self._outbox, []
        if self.injector is not None:
            out.extend(self.injector.due(t))
        return out
