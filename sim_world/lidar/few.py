"""The (robot, primitive) pairs and beam runs of a scan of few robots, in plain Python floats.

A scan of one or two robots in an 8-body world has a few dozen (robot, primitive) pairs:
working them out as arrays costs ~60 numpy calls of fixed overhead (~1-3 us each), more than
the arithmetic itself, so up to ``FEW_PAIRS`` candidate pairs
:func:`sim_world.lidar.prune.pruned_ranges` uses :func:`few_runs`, a loop over the pairs, and
keeps numpy for the per-triple kernels.

Bits: every value a kernel sees (relx, rely, c, ax, ay, num_t, and the segment edges and
lengths taken from :class:`~sim_world.lidar.spec.ScanGeometry`) is the same sequence of
IEEE double operations as in the array path, so it is equal bit for bit. Angles (hypot,
asin, atan2, the modulo) only choose which beams to evaluate; there libm and numpy may
differ by an ulp, which moves an interval edge by ~1e-16 rad against the 1e-6 rad padding,
and the triples reach ``np.minimum.at`` in the same order as in the array path.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sim_world.lidar.spec import ScanGeometry

__all__ = ["COLLINEAR", "CROSSING", "DISC", "FEW_PAIRS", "Group", "few_runs"]

# kernel of a group of triples: disc_t on [relx, rely, c]; crossing_t on [ax, ay, ex, ey,
# elen, cross(a, e)] (sensor off the segment's line); segment_t on the first five
DISC, CROSSING, COLLINEAR = 0, 1, 2
#: (kernel, first triple, end triple, per-triple values (k, T)), in minimum.at order
Group = tuple[int, int, int, np.ndarray]
#: up to this many (robot, primitive) candidate pairs the Python loop is used. Measured
#: break-even: ~100 candidates when all are in range (swap8, 8 robots: 0.52 vs 0.58 ms),
#: ~350 when most are out of range (64-robot circle, 4 robots: 0.43 vs 0.51 ms)
FEW_PAIRS = 160
_TWO_PI = 2.0 * math.pi
_WIDTH = (3, 6, 6)  # values per run of each kernel


def few_runs(
    p: np.ndarray, rounds: np.ndarray, idx: np.ndarray, geo: ScanGeometry, reach: float,
    tol: float,
) -> tuple[np.ndarray, list[Group]]:
    """Flat (robot * B + beam) index of every triple to evaluate, and the groups of triples.

    p (R, 3) poses, rounds (K, 3) discs then map circles, idx (R,) own body (-1: none);
    reach: m, primitives farther than this are skipped; tol: m, closer than this the
    sensor takes every beam. Same triples, in the same order, as the array path.
    """
    beams, inc, off0, pad2, single = geo.beams, geo.inc, geo.off0, geo.pad2, geo.single
    last = beams - 1
    # per kernel: (first flat index, length) of each run and its values, pieces and then
    # the pieces wrapped past beam B - 1
    runs: list[list[tuple[int, int]]] = [[], [], []]
    wraps: list[list[tuple[int, int]]] = [[], [], []]
    run_vals: list[list[float]] = [[], [], []]
    wrap_vals: list[list[float]] = [[], [], []]

    def add(kind: int, row: int, yaw: float, start: float, width: float,
            vals: tuple[float, ...]) -> None:
        """The runs of the beams in [start, start + width] padded (as in _beam_runs)."""
        off = (start - yaw - off0) % _TWO_PI  # [0, 2 pi]: the piece starts at beam >= 0
        end = off + width + pad2
        lo, hi = math.ceil(off / inc), math.floor(end / inc)
        if hi > last:
            hi = last
        if hi >= lo:
            runs[kind].append((row + lo, hi - lo + 1))
            run_vals[kind].extend(vals)
        hi = math.floor((end - _TWO_PI) / inc)  # the wrapped piece starts at beam 0
        if hi >= 0:
            wraps[kind].append((row, min(hi, last) + 1))
            wrap_vals[kind].extend(vals)

    own = idx.tolist()
    discs = rounds.tolist()
    for i, (px, py, yaw) in enumerate(p.tolist()):
        row = i * beams
        mine = own[i]
        for k, (cx, cy, r) in enumerate(discs):
            if k == mine:
                continue
            relx, rely = cx - px, cy - py
            dist = math.hypot(relx, rely)
            if not dist - r <= reach:
                continue
            c = relx * relx + rely * rely - r * r
            if dist <= r + tol or single:  # inside or on the rim: every beam
                runs[DISC].append((row, beams))
                run_vals[DISC].extend((relx, rely, c))
            else:
                ratio = r / dist
                half = math.asin(ratio if ratio < 1.0 else 1.0)
                add(DISC, row, yaw, math.atan2(rely, relx) - half, 2.0 * half, (relx, rely, c))
        for sx, sy, ex, ey, e2, elen in geo.seg_rows:
            ax, ay = sx - px, sy - py
            u = -(ax * ex + ay * ey) / e2
            u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
            if not math.hypot(ax + u * ex, ay + u * ey) <= reach:
                continue
            num_t = ax * ey - ay * ex  # cross(a, e)
            vals = (ax, ay, ex, ey, elen, num_t)
            near = abs(num_t) <= tol * elen  # on (or by) the segment's line: full kernel
            kind = COLLINEAR if near else CROSSING
            if near or single:
                runs[kind].append((row, beams))
                run_vals[kind].extend(vals)
                continue
            bx, by = ax + ex, ay + ey  # far end from the origin
            a1 = math.atan2(ay, ax)
            sweep = math.atan2(ax * by - ay * bx, ax * bx + ay * by)  # end 1 -> end 2
            add(kind, row, yaw, a1 if sweep >= 0.0 else a1 + sweep, abs(sweep), vals)
    every_run = [r for g in range(3) for r in runs[g] + wraps[g]]
    if not every_run:
        return np.empty(0, dtype=np.int64), []
    first, lengths = np.array(every_run, dtype=np.int64).T
    ends = lengths.cumsum()
    flat = (first - (ends - lengths)).repeat(lengths) + np.arange(int(ends[-1]))
    groups: list[Group] = []
    r0 = t0 = 0
    for g in range(3):
        n = len(runs[g]) + len(wraps[g])
        if n == 0:
            continue
        r1 = r0 + n
        t1 = int(ends[r1 - 1])
        v = np.array(run_vals[g] + wrap_vals[g]).reshape(n, _WIDTH[g]).T
        groups.append((g, t0, t1, v.repeat(lengths[r0:r1], axis=1)))
        r0, t0 = r1, t1
    return flat, groups
