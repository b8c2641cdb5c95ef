"""The live terminal view of ``insetnav up`` (rich), fed by what the launcher observes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from schemas.messages import AgentStatus, SimEvent, WorldState

__all__ = ["RunView", "render"]


@dataclass
class RunView:
    """Everything the dashboard shows; updated by the launcher's monitor loop."""

    scenario: str
    robot_ids: list[str]
    goals: dict[str, tuple[float, float]]
    lockstep: bool
    world: WorldState | None = None
    statuses: dict[str, AgentStatus] = field(default_factory=dict)
    collisions: list[SimEvent] = field(default_factory=list)
    arrived: set[str] = field(default_factory=set)
    wall_elapsed_s: float = 0.0

    def min_clearance(self) -> float | None:
        if self.world is None or len(self.world.bodies) < 2:
            return None
        best = math.inf
        bodies = self.world.bodies
        for i, a in enumerate(bodies):
            for b in bodies[i + 1:]:
                if a.kind == "robot" or b.kind == "robot":
                    gap = math.hypot(a.x - b.x, a.y - b.y) - a.radius - b.radius
                    best = min(best, gap)
        return best


def render(view: RunView) -> Group:
    positions = {} if view.world is None else {b.id: b for b in view.world.bodies}
    table = Table(expand=False, header_style="bold")
    for column in ("robot", "to goal (m)", "speed (m/s)", "state", "plans", "plan ms p50",
                   "rejected"):
        table.add_column(column, justify="right" if column != "state" else "left")
    for rid in view.robot_ids:
        body = positions.get(rid)
        gx, gy = view.goals[rid]
        dist = "-" if body is None else f"{math.hypot(body.x - gx, body.y - gy):.2f}"
        speed = "-" if body is None else f"{abs(body.v):.2f}"
        status = view.statuses.get(rid)
        state = "arrived" if rid in view.arrived else (status.state if status else "starting")
        style = {"arrived": "green", "navigating": "cyan", "stale": "red",
                 "estop": "red", "holding": "yellow"}.get(state, "")
        table.add_row(rid, dist, speed, Text(state, style=style),
                      str(status.plans) if status else "-",
                      f"{status.compute_ms_median:.2f}" if status else "-",
                      str(sum(status.rejected.values())) if status else "-")
    sim_t = 0.0 if view.world is None else view.world.stamp
    clearance = view.min_clearance()
    rtf = sim_t / view.wall_elapsed_s if view.wall_elapsed_s > 0 else 0.0
    summary = Text.assemble(
        ("sim time ", "dim"), f"{sim_t:6.1f} s   ",
        ("wall ", "dim"), f"{view.wall_elapsed_s:6.1f} s   ",
        ("x real time ", "dim"), f"{rtf:4.1f}   ",
        ("min clearance ", "dim"),
        ("-" if clearance is None else f"{clearance:.3f} m   "),
        ("collisions ", "dim"),
        (str(len(view.collisions)), "bold red" if view.collisions else "green"),
        ("   arrived ", "dim"), f"{len(view.arrived)}/{len(view.robot_ids)}",
    )
    mode = "lockstep" if view.lockstep else "real time"
    return Group(Panel(summary, title=f"insetnav up: {view.scenario} ({mode})"), table)
