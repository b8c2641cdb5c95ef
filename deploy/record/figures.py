"""The figures of ``insetnav report`` (matplotlib, Agg backend, no display, no pyplot state).

* ``trajectories.png``: top view, paths, starts (o), goals (x), and at a few instants each
  robot's disc, adopted invariant set (circle) and waypoint, as the paper's Fig. 7/8 top row.
* ``trajectories_xyt.png``: the x-y-t view of Fig. 8's bottom row.
* ``clearance.png``: each robot's least clearance (to any body or the static map) over time.
* ``planner.png``: histogram of planner compute times.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from schemas.messages import PlanInfo, WorldState
from sim_world.geometry import StaticMap, disc_clearance_to_map
from sim_world.monitor.metrics import pairwise_clearance

if TYPE_CHECKING:
    from deploy.record.recording import Recording

__all__ = ["FIGURES", "Track", "clearance_series", "draw_all", "draw_clearance",
           "draw_planner", "draw_trajectories", "draw_xyt", "plan_at", "snapshot_times",
           "tracks_of"]

#: file names, in the order :func:`draw_all` returns them
FIGURES: Final = ("trajectories.png", "trajectories_xyt.png", "clearance.png", "planner.png")
_DPI: Final = 130
_SNAPSHOT_STYLES: Final = ("dotted", "dashed", "solid")


@dataclass(frozen=True)
class Track:
    """One body over the recording: times t (N,) s, positions xy (N, 2) m, radius m."""

    id: str
    kind: str
    radius: float
    t: np.ndarray
    xy: np.ndarray

    def at(self, t: float) -> np.ndarray | None:
        """(2,) m: the last recorded position at or before ``t``; None before the first."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return None if i < 0 else self.xy[i]


def tracks_of(states: Sequence[WorldState]) -> dict[str, Track]:
    """Every body's track from ground-truth states (in stamp order), robots first."""
    rows: dict[str, list[tuple[float, float, float]]] = {}
    info: dict[str, tuple[str, float]] = {}
    for state in states:
        for b in state.bodies:
            rows.setdefault(b.id, []).append((state.stamp, b.x, b.y))
            info[b.id] = (b.kind, b.radius)
    order = sorted(rows, key=lambda i: (info[i][0] != "robot", i))
    out = {}
    for body_id in order:
        arr = np.asarray(rows[body_id], dtype=np.float64)
        out[body_id] = Track(body_id, info[body_id][0], info[body_id][1], arr[:, 0], arr[:, 1:])
    return out


def clearance_series(states: Sequence[WorldState], smap: StaticMap
                     ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times (T,) s and per robot its least clearance (T,) m to any body or the static map
    at each state (NaN where the robot is absent)."""
    t = np.array([s.stamp for s in states], dtype=np.float64)
    robots = sorted({b.id for s in states for b in s.bodies if b.kind == "robot"})
    series = {rid: np.full(t.size, np.nan) for rid in robots}
    for k, state in enumerate(states):
        if not state.bodies:
            continue
        p = np.array([(b.x, b.y) for b in state.bodies])
        r = np.array([b.radius for b in state.bodies])
        least = np.minimum(pairwise_clearance(p, r).min(axis=1), disc_clearance_to_map(p, r, smap))
        for i, b in enumerate(state.bodies):
            if b.kind == "robot":
                series[b.id][k] = least[i]
    return t, series


def plan_at(plans: Sequence[PlanInfo], t: float) -> PlanInfo | None:
    """The last plan adopted at or before ``t`` (plans in stamp order)."""
    i = bisect.bisect_right([p.stamp for p in plans], t) - 1
    return None if i < 0 else plans[i]


def snapshot_times(t0: float, t_end: float, n: int = 3) -> np.ndarray:
    """``n`` instants in (t0, t_end): the middles of ``n`` equal parts (1/6, 1/2, 5/6 for 3)."""
    if n < 1 or not t_end >= t0:
        return np.empty(0)
    return t0 + (t_end - t0) * (np.arange(n) + 0.5) / n


def _colour(i: int, n: int) -> tuple[float, float, float, float]:
    from matplotlib import colormaps

    if n <= 10:
        return colormaps["tab10"](i)
    return colormaps["turbo"](0.05 + 0.9 * i / max(1, n - 1))


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _draw_static(ax: object, smap: StaticMap) -> None:
    for x1, y1, x2, y2 in smap.segments:
        ax.plot([x1, x2], [y1, y2], color="0.3", lw=2.0)  # type: ignore[attr-defined]
    for cx, cy, r in smap.circles:
        ax.add_patch(Circle((cx, cy), r, color="0.55"))  # type: ignore[attr-defined]


def draw_trajectories(tracks: dict[str, Track], plans: dict[str, list[PlanInfo]],
                      goals: dict[str, tuple[float, float]], smap: StaticMap,
                      instants: np.ndarray, path: Path, title: str) -> Path:
    """Top view: paths, starts, goals; discs, invariant sets and waypoints at ``instants``."""
    fig = _figure(7.0, 6.4)
    ax = fig.add_subplot()
    _draw_static(ax, smap)
    robots = [tr for tr in tracks.values() if tr.kind == "robot"]
    for i, tr in enumerate(robots):
        c = _colour(i, len(robots))
        ax.plot(tr.xy[:, 0], tr.xy[:, 1], color=c, lw=1.2, label=tr.id)
        ax.plot(*tr.xy[0], "o", color=c, mfc="none", ms=7, mew=1.5)
        if tr.id in goals:
            ax.plot(*goals[tr.id], "x", color=c, ms=8, mew=2)
        for style, t in zip(_SNAPSHOT_STYLES[-len(instants):], instants, strict=True):
            here = tr.at(float(t))
            if here is not None:
                ax.add_patch(Circle(tuple(here), tr.radius, color=c, alpha=0.35, lw=0))
            plan = plan_at(plans.get(tr.id, []), float(t))
            if plan is not None and plan.radius > 0:
                ax.add_patch(Circle((plan.pose_x, plan.pose_y), plan.radius, fill=False,
                                    ec=c, ls=style, lw=1.0))
                ax.plot(plan.waypoint_x, plan.waypoint_y, "+", color=c, ms=6, mew=1.2)
    for tr in tracks.values():
        if tr.kind != "robot":
            ax.plot(tr.xy[:, 0], tr.xy[:, 1], color="0.5", lw=1.0, ls="--")
            for t in instants:
                here = tr.at(float(t))
                if here is not None:
                    ax.add_patch(Circle(tuple(here), tr.radius, color="0.5", alpha=0.3, lw=0))
    xmin, ymin, xmax, ymax = smap.bounds
    pad = 0.02 * max(xmax - xmin, ymax - ymin)  # walls on the bounds stay visible
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    stamps = ", ".join(f"{t:.1f}" for t in instants)
    ax.set_title(f"{title}\no start, x goal; discs, invariant sets (circles) and waypoints (+) "
                 f"at t = {stamps} s ({', '.join(_SNAPSHOT_STYLES[-len(instants):])})",
                 fontsize=9)
    if len(robots) <= 16:
        ax.legend(fontsize=7, loc="upper right", ncols=2 if len(robots) > 8 else 1)
    fig.savefig(path)
    return path


def draw_xyt(tracks: dict[str, Track], path: Path, title: str) -> Path:
    """x-y-t view: each body's trajectory as a curve in (x, y, t)."""
    fig = _figure(7.0, 6.4)
    ax = fig.add_subplot(projection="3d")
    robots = [tr for tr in tracks.values() if tr.kind == "robot"]
    for i, tr in enumerate(robots):
        ax.plot(tr.xy[:, 0], tr.xy[:, 1], tr.t, color=_colour(i, len(robots)), lw=1.2)
    for tr in tracks.values():
        if tr.kind != "robot":
            ax.plot(tr.xy[:, 0], tr.xy[:, 1], tr.t, color="0.5", lw=1.0, ls="--")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("t (s)")
    ax.set_title(title, fontsize=9)
    fig.savefig(path)
    return path


def draw_clearance(t: np.ndarray, series: dict[str, np.ndarray], path: Path,
                   title: str) -> Path:
    """Each robot's least clearance over time, with the zero (contact) line."""
    fig = _figure(7.5, 4.0)
    ax = fig.add_subplot()
    for i, (rid, c) in enumerate(series.items()):
        ax.plot(t, c, color=_colour(i, len(series)), lw=1.0, label=rid)
    ax.axhline(0.0, color="red", lw=1.0, ls="--")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("least clearance (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    if len(series) <= 24:
        fig.legend(fontsize=7, ncols=2 if len(series) > 12 else 1, loc="outside right upper")
    fig.savefig(path)
    return path


def draw_planner(compute_ms: np.ndarray, path: Path, title: str) -> Path:
    """Histogram of planner compute times (ms), with median and p99 marked."""
    fig = _figure(6.5, 4.0)
    ax = fig.add_subplot()
    values = np.asarray(compute_ms, dtype=np.float64)
    if values.size:
        hi = float(values.max())
        ax.hist(values, bins=np.linspace(0.0, hi * 1.02 if hi > 0 else 1.0, 60), color="C0")
        for q, style in ((50, "-"), (99, "--")):
            v = float(np.percentile(values, q))
            ax.axvline(v, color="k", ls=style, lw=1.0, label=f"p{q} {v:.2f} ms")
        ax.legend(fontsize=8)
        ax.set_yscale("log")  # the tail (slow plans) matters as much as the bulk
    ax.set_xlabel("planner compute time (ms)")
    ax.set_ylabel("plans")
    ax.set_title(f"{title}: {values.size} plans", fontsize=9)
    fig.savefig(path)
    return path


def draw_all(rec: Recording, metrics: dict, smap: StaticMap, out: Path) -> list[Path]:
    """Every figure of a recording into ``out``; returns the paths (order of FIGURES)."""
    tracks = tracks_of(rec.states)
    if rec.scenario is not None:
        goals = {r.id: (r.goal[0], r.goal[1]) for r in rec.scenario.robots}
    else:
        goals = {rid: (g.x, g.y) for rid, g in rec.goals.items()}
    t0 = rec.states[0].stamp
    makespan = metrics.get("makespan_s")
    t_end = makespan if makespan is not None else rec.states[-1].stamp
    name = metrics.get("scenario", "run")
    ok = "success" if metrics.get("success") else "no success"
    clearance = metrics.get("min_clearance_m")
    c_text = "-" if clearance is None else f"{clearance:.3f} m"
    compute = np.array([p.compute_ms for plans in rec.plans.values() for p in plans
                        if p.status != "holding" or p.compute_ms > 0])
    t, series = clearance_series(rec.states, smap)
    return [
        draw_trajectories(tracks, rec.plans, goals, smap, snapshot_times(t0, t_end), out
                          / FIGURES[0], f"{name}: {ok}, makespan {makespan} s"),
        draw_xyt(tracks, out / FIGURES[1],
                 f"{name}: x-y-t trajectories; {metrics.get('n_collisions')} collisions, "
                 f"least clearance {c_text}"),
        draw_clearance(t, series, out / FIGURES[2],
                       f"{name}: least clearance per robot (to bodies and walls); "
                       f"overall {c_text}"),
        draw_planner(compute, out / FIGURES[3], f"{name}: planner compute time"),
    ]
