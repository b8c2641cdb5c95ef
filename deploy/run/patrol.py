"""``[sim] patrol``: robots drive back and forth between their start and goal until stopped.

The launcher judges arrival on the ground truth it already reads and sends the next goal on
the robot's latched goal key, as an operator would (``insetnav goal``); soak runs use it.
"""

from __future__ import annotations

import math

from deploy.run.dashboard import RunView
from schemas.bus import TypedPublisher
from schemas.messages import Goal, WorldState
from schemas.scenario import Scenario

__all__ = ["Patrol"]


class Patrol:
    """``[sim] patrol``: a robot that reached its goal gets the other end of its route next.

    Arrival is judged as sim_world judges it (ground-truth centre within the robot's goal
    tolerance, on the WorldState the launcher already reads); the new goal goes out on the
    robot's latched goal key, as any operator goal would. A leg is one arrival; a lap is
    a round trip (two legs). Seeing one WorldState twice counts nothing twice: the target
    has flipped, and a patrol's ends are farther apart than the tolerance (scenario check).
    """

    def __init__(self, scenario: Scenario, pubs: dict[str, TypedPublisher[Goal]],
                 goals: dict[str, tuple[str, str]]) -> None:
        self._pubs = pubs
        self._ends = {r.id: ((r.start[0], r.start[1]), (float(goals[r.id][0]),
                                                         float(goals[r.id][1])))
                      for r in scenario.robots}
        self._tolerance = {r.id: r.goal_tolerance for r in scenario.resolved_robots()}
        self._target = dict.fromkeys(self._ends, 1)  # index into _ends: 1 = the scenario goal
        self.legs = dict.fromkeys(self._ends, 0)

    def update(self, world: WorldState, view: RunView) -> None:
        for body in world.bodies:
            ends = self._ends.get(body.id)
            if body.kind != "robot" or ends is None:
                continue
            tol = self._tolerance[body.id]
            x, y = ends[self._target[body.id]]
            if math.hypot(body.x - x, body.y - y) > tol:
                continue
            self.legs[body.id] += 1
            self._target[body.id] ^= 1
            x, y = ends[self._target[body.id]]
            self._pubs[body.id].put(Goal(stamp=world.stamp, x=x, y=y, tolerance=tol))
            view.goals[body.id] = (x, y)

    def summary(self) -> dict[str, dict[str, int]]:
        return {"legs": dict(self.legs), "laps": {r: n // 2 for r, n in self.legs.items()}}
