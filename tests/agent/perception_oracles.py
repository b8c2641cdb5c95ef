"""Brute-force references for the segmentation tests: every rule written out as a plain loop
over beams and pieces, sharing nothing with agent.perception.segment but its parameters.

The float expressions are the ones deploy/docs/perception.md states (same operands, same
order), so where the fast path is exact the comparison can be exact too.
"""

from __future__ import annotations

import math

import numpy as np

from agent.perception.params import PerceptionParams

__all__ = ["body_candidates_ref", "iepf_ref", "locally_straight_ref", "runs_ref",
           "structure_ref"]


def runs_ref(inside: list[bool], cont: list[bool]) -> list[list[int]]:
    """Maximal runs of inside beams, by walking from every beam that starts one (inside,
    not continuing its predecessor); all inside and none starting: one closed ring."""
    n = len(inside)
    starts = [i for i in range(n) if inside[i] and not cont[i]]
    if not starts:
        return [list(range(n))] if n and all(inside) else []
    runs = []
    for s in starts:
        run, i = [s], (s + 1) % n
        while i != s and inside[i] and cont[i]:
            run.append(i)
            i = (i + 1) % n
        runs.append(run)
    return runs


def locally_straight_ref(points: np.ndarray, labels: list[int], tol: float,
                         full_turn: bool) -> list[bool]:
    """Beams covered by a window of five beams whose three inner points are within tol of
    the chord of its outer two, the window's ends and centre in one cluster (clusters run
    in scan order, so the whole window is, but for a ring missing the window's one other
    beam); windows wrap only on a full turn."""
    n = len(labels)
    x, y = points[:, 0].tolist(), points[:, 1].tolist()
    ok = [False] * n
    for i in range(n):
        if not full_turn and (i < 2 or i > n - 3):
            continue
        w = [(i + k) % n for k in range(-2, 3)]
        if labels[i] < 0 or labels[w[0]] != labels[i] or labels[w[4]] != labels[i]:
            continue
        ax, ay = x[w[0]], y[w[0]]
        dx, dy = x[w[4]] - ax, y[w[4]] - ay
        lim = tol * math.hypot(dx, dy)
        ok[i] = all(abs((x[j] - ax) * dy - (y[j] - ay) * dx) <= lim for j in w[1:4])
    return [any(ok[(i + k) % n] for k in range(-2, 3)) for i in range(n)]


def iepf_ref(xs: list[float], ys: list[float], a: int, b: int, tol: float, n_min: int,
             l_min2: float) -> list[tuple[int, int]]:
    """Recursive end-point fit of points a..b: split at the first point farthest from the
    chord while that is beyond tol; keep straight pieces whose chord^2 is at least l_min2;
    a zero chord (a closed loop) splits in the middle; pieces under n_min points go."""
    if b - a + 1 < n_min:
        return []
    ax, ay = xs[a], ys[a]
    dx, dy = xs[b] - ax, ys[b] - ay
    length = math.hypot(dx, dy)
    if length == 0.0:
        if b - a < 2:
            return []
        mid = a + (b - a) // 2
        return (iepf_ref(xs, ys, a, mid, tol, n_min, l_min2)
                + iepf_ref(xs, ys, mid, b, tol, n_min, l_min2))
    dist = [abs((xs[i] - ax) * dy - (ys[i] - ay) * dx) for i in range(a, b + 1)]
    m = max(range(len(dist)), key=lambda k: (dist[k], -k))  # the first largest
    if dist[m] > tol * length:
        return (iepf_ref(xs, ys, a, a + m, tol, n_min, l_min2)
                + iepf_ref(xs, ys, a + m, b, tol, n_min, l_min2))
    return [(a, b)] if length * length >= l_min2 else []


def structure_ref(points: np.ndarray, good: list[bool], labels: list[int], link: list[bool],
                  full_turn: bool, spacing: float,
                  p: PerceptionParams) -> tuple[list[bool], list[bool]]:
    """Wall beams and beams on a wall's line, by the rule of segment.structure_mask."""
    n = len(good)
    tol, n_min, l_min2 = p.line_tol_m, p.line_min_beams, p.line_min_length_m ** 2
    straight = locally_straight_ref(points, labels, tol, full_turn)
    cont = [link[i] and straight[i - 1] for i in range(n)]
    mask = [False] * n
    walls: list[tuple[int, int]] = []
    for run in runs_ref(straight, cont):
        if len(run) < n_min:
            continue
        qx, qy = [float(points[i, 0]) for i in run], [float(points[i, 1]) for i in run]
        bx, by = max(qx) - min(qx), max(qy) - min(qy)
        if bx * bx + by * by < l_min2:
            continue
        for a, b in iepf_ref(qx, qy, 0, len(run) - 1, tol, n_min, l_min2):
            walls.append((run[a], run[b]))
            for i in run[a:b + 1]:
                mask[i] = True
    on_line = list(mask)
    graze = math.sin(min(1.5 * p.break_lambda, 0.5 * math.pi))
    joins = []
    for i in range(n):
        if not good[i] or mask[i]:
            continue
        qx, qy = float(points[i, 0]), float(points[i, 1])
        rho = math.hypot(qx, qy)
        join = False
        for f, e in walls:
            px, py = float(points[f, 0]), float(points[f, 1])
            sx, sy = float(points[e, 0]) - px, float(points[e, 1]) - py
            length = math.hypot(sx, sy)
            dx, dy = sx / length, sy / length
            rx, ry = qx - px, qy - py
            if abs(rx * dy - ry * dx) > tol:
                continue
            on_line[i] = True
            along = rx * dx + ry * dy
            cross = abs(qx * dy - qy * dx)
            ext = p.line_min_length_m + 4.0 * (rho * rho * spacing / max(cross, 1e-9))
            join = join or -ext <= along <= length + ext or cross < graze * rho
        if join:
            joins.append(i)
    for i in joins:
        mask[i] = True
    return mask, on_line


def body_candidates_ref(ranges: np.ndarray, good: list[bool], link: list[bool],
                        structure: list[bool], on_line: list[bool], full_turn: bool,
                        range_max: float,
                        p: PerceptionParams) -> tuple[list[list[int]], list[tuple[bool, bool]]]:
    """Runs of linked non-structure beams, less those wholly on a wall's line, and whether
    each edge may be hidden: the beam beyond it is not clearly farther (or is outside a
    partial field of view)."""
    n = len(good)
    r = [float(v) for v in ranges]
    free = [good[i] and not structure[i] for i in range(n)]
    runs = [run for run in runs_ref(free, [link[i] and free[i - 1] for i in range(n)])
            if not all(on_line[i] for i in run)]
    occluded = []
    for run in runs:
        flags = []
        for edge, beyond in ((run[0], run[0] - 1), (run[-1], run[-1] + 1)):
            if not full_turn and not 0 <= beyond < n:
                flags.append(True)
                continue
            rn = r[beyond % n]
            clear = rn == math.inf or (math.isfinite(rn) and (rn > range_max
                                                              or rn > r[edge] + p.break_min_m))
            flags.append(not clear)
        occluded.append((flags[0], flags[1]))
    return runs, occluded
