"""Social force model for simulated people (pure, vectorised over the crowd).

Each person i is a disc that accelerates toward a desired velocity and is pushed by the
people, robots and walls around it (semi-implicit Euler on ``dv/dt = f``, per unit mass):

* **goal** (Helbing & Molnar 1995): ``(v0_i e_i - v_i) / tau`` with e_i the unit vector to
  the goal; within ``arrive_m`` of the goal the desired speed ramps down linearly, so a
  person stops on a final goal instead of orbiting it.
* **people and robots** (Moussaid et al. 2009, Proc. R. Soc. B 276:2755, their Eq. 2-4):
  ``f_ij = -A exp(-d/B) [exp(-(n' B theta)^2) t + K exp(-(n B theta)^2) n]`` with
  ``D = lambda (v_i - v_j) + e_ij`` (e_ij: unit vector from i to j), ``t = D/|D|``,
  ``n`` the left normal of t, ``B = gamma |D|``, theta the signed angle from t to e_ij and
  ``K = sign(theta)`` (+1 when theta is exactly 0: a head-on pair both step to their right).
  Robots are repulsors like people (people treat a robot as another walker); robots feel
  nothing from this model.
* **walls and static obstacles** (Helbing & Molnar 1995): ``(U0/R) exp(-d/R)`` along the
  normal from the nearest point of every segment and circle, d measured from the person's
  centre as in the paper (with the body's radius on top, walls would squeeze a corridor's
  people into each other).
* **body contact** (Helbing, Farkas & Vicsek 2000, Nature 407:487): ``k/m * overlap`` along
  the normal when discs overlap a person, robot or obstacle.

Between people and robots ``d`` is the surface-to-surface distance: they are discs here, and
Moussaid's point-pedestrian range would let them bump at walking speed.
Speeds are capped at ``max_speed_factor * v0_i`` (Helbing & Molnar: 1.3) and at each
person's ``v_max`` (sim_world's human speed limit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap

__all__ = ["Discs", "SocialForceFn", "SocialForceParams", "make_social_force",
           "social_accelerations"]


@dataclass(frozen=True)
class SocialForceParams:
    """Model parameters; the defaults are the published ones.

    tau s: relaxation time (Helbing & Molnar 1995: 0.5).
    a m/s^2, gamma m, lam s/m, n, n_prime (in 1/m with B in m): interaction strength,
    range scale, weight of the relative velocity, angular decay of the speed and the
    direction terms (Moussaid et al. 2009: 4.5, 0.35, 2.0, 2.0, 3.0).
    wall_u0 m^2/s^2, wall_r m: wall potential strength and range (Helbing & Molnar: 10, 0.2).
    contact_k 1/s^2: body stiffness per unit mass (Helbing, Farkas & Vicsek 2000:
    1.2e5 kg/s^2 over 80 kg = 1500).
    max_speed_factor: speed cap over the desired speed (Helbing & Molnar: 1.3).
    arrive_m m: desired speed ramps to 0 within this distance of the goal.
    """

    tau: float = 0.5
    a: float = 4.5
    gamma: float = 0.35
    lam: float = 2.0
    n: float = 2.0
    n_prime: float = 3.0
    wall_u0: float = 10.0
    wall_r: float = 0.2
    contact_k: float = 1500.0
    max_speed_factor: float = 1.3
    arrive_m: float = 0.5


@dataclass(frozen=True)
class Discs:
    """Moving discs: positions (N, 2) m, velocities (N, 2) m/s (world frame), radii (N,) m."""

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray

    @staticmethod
    def empty() -> Discs:
        return Discs(np.empty((0, 2)), np.empty((0, 2)), np.empty(0))


#: (people, goals (H, 2) m, desired speeds (H,) m/s, speed limits (H,) m/s, robots, map, dt s)
#: -> (positions (H, 2) m, velocities (H, 2) m/s) after one step
SocialForceFn = Callable[
    [Discs, np.ndarray, np.ndarray, np.ndarray, Discs, StaticMap, float],
    tuple[np.ndarray, np.ndarray],
]


def make_social_force(params: SocialForceParams | None = None) -> SocialForceFn:
    """Validate ``params`` once and return the step function of the model."""
    p = params if params is not None else SocialForceParams()
    for f in fields(p):
        value = getattr(p, f.name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise WorldConfigError(f"social force parameter {f.name} must be > 0, got {value!r}")
    if p.max_speed_factor < 1.0:
        raise WorldConfigError("social force max_speed_factor must be >= 1")

    def step(people: Discs, goals: np.ndarray, speeds: np.ndarray, v_max: np.ndarray,
             robots: Discs, smap: StaticMap, dt: float) -> tuple[np.ndarray, np.ndarray]:
        pos, vel, rad = _checked(people, "people")
        robot_arrays = _checked(robots, "robots")
        h = pos.shape[0]
        g = np.asarray(goals, dtype=np.float64)
        v0 = np.asarray(speeds, dtype=np.float64).reshape(-1)
        vm = np.asarray(v_max, dtype=np.float64).reshape(-1)
        if g.shape != (h, 2) or v0.shape != (h,) or vm.shape != (h,):
            raise InvalidInputError("goals (H, 2), speeds (H,) and v_max (H,) must match people")
        if not (np.all(np.isfinite(g)) and np.all(v0 >= 0.0) and np.all(vm >= 0.0)):
            raise InvalidInputError("goals must be finite, speeds and v_max >= 0")
        if not (math.isfinite(dt) and dt > 0.0):
            raise InvalidInputError(f"dt must be finite and > 0, got {dt!r}")
        if h == 0:
            return pos.copy(), vel.copy()
        acc = _accelerations(p, (pos, vel, rad), robot_arrays, g, v0, smap)
        new_v = vel + acc * dt
        cap = np.minimum(p.max_speed_factor * v0, vm)
        speed = np.hypot(new_v[:, 0], new_v[:, 1])
        over = speed > cap
        if over.any():
            new_v[over] *= (cap[over] / speed[over])[:, None]
        return pos + new_v * dt, new_v

    return step


def social_accelerations(p: SocialForceParams, people: Discs, goals: np.ndarray,
                         speeds: np.ndarray, robots: Discs, smap: StaticMap) -> np.ndarray:
    """Total force per unit mass on each person, (H, 2) m/s^2 (see the module docstring).

    goals (H, 2) m, speeds (H,) m/s: desired goal and speed of each person.
    """
    return _accelerations(p, _checked(people, "people"), _checked(robots, "robots"),
                          np.asarray(goals, dtype=np.float64).reshape(-1, 2),
                          np.asarray(speeds, dtype=np.float64).reshape(-1), smap)


_Arrays = tuple[np.ndarray, np.ndarray, np.ndarray]


def _accelerations(p: SocialForceParams, people: _Arrays, robots: _Arrays, goals: np.ndarray,
                   speeds: np.ndarray, smap: StaticMap) -> np.ndarray:
    pos, vel, rad = people
    rpos, rvel, rrad = robots
    # goal attraction, with the arrival ramp
    to_goal = goals - pos
    dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
    ramp = np.minimum(1.0, dist / p.arrive_m)
    unit = to_goal / np.where(dist > 0.0, dist, 1.0)[:, None]
    acc = ((speeds * ramp)[:, None] * unit - vel) / p.tau
    # every other person and every robot, as one (H, M) interaction
    opos = np.vstack([pos, rpos])
    ovel = np.vstack([vel, rvel])
    orad = np.concatenate([rad, rrad])
    acc += _pair_forces(p, pos, vel, rad, opos, ovel, orad)
    acc += _static_forces(p, pos, rad, smap)
    return acc


def _pair_forces(p: SocialForceParams, pos: np.ndarray, vel: np.ndarray, rad: np.ndarray,
                 opos: np.ndarray, ovel: np.ndarray, orad: np.ndarray) -> np.ndarray:
    h = pos.shape[0]
    dx = opos[None, :, 0] - pos[:, None, 0]  # (H, M) from i to j
    dy = opos[None, :, 1] - pos[:, None, 1]
    centre = np.hypot(dx, dy)
    valid = centre > 0.0
    valid[np.arange(h), np.arange(h)] = False  # nobody pushes themself
    safe = np.where(valid, centre, 1.0)
    ex, ey = dx / safe, dy / safe
    d = centre - rad[:, None] - orad[None, :]
    big_dx = p.lam * (vel[:, None, 0] - ovel[None, :, 0]) + ex
    big_dy = p.lam * (vel[:, None, 1] - ovel[None, :, 1]) + ey
    big = np.hypot(big_dx, big_dy)
    big_safe = np.where(big > 0.0, big, 1.0)
    tx, ty = big_dx / big_safe, big_dy / big_safe
    nx, ny = -ty, tx  # left normal of t
    theta = np.arctan2(tx * ey - ty * ex, tx * ex + ty * ey)  # signed angle from t to e
    k = np.where(theta < 0.0, -1.0, 1.0)
    b = p.gamma * big_safe
    base = p.a * np.exp(-np.maximum(d, 0.0) / b)
    speed_term = base * np.exp(-(p.n_prime * b * theta) ** 2)
    angle_term = base * k * np.exp(-(p.n * b * theta) ** 2)
    # |D| == 0 (j approaching exactly at the speed that cancels e): no direction, no force
    live = valid & (big > 0.0)
    fx = np.where(live, -(speed_term * tx + angle_term * nx), 0.0)
    fy = np.where(live, -(speed_term * ty + angle_term * ny), 0.0)
    push = np.where(valid, p.contact_k * np.maximum(-d, 0.0), 0.0)  # body contact, away from j
    fx -= push * ex
    fy -= push * ey
    return np.stack([fx.sum(axis=1), fy.sum(axis=1)], axis=1)


def _static_forces(p: SocialForceParams, pos: np.ndarray, rad: np.ndarray,
                   smap: StaticMap) -> np.ndarray:
    """Wall potential and contact of every segment and circle obstacle, (H, 2) m/s^2."""
    near_x, near_y = [], []
    seg = smap.segments
    if seg.shape[0]:
        ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        u = ((pos[:, None, 0] - seg[None, :, 0]) * ex + (pos[:, None, 1] - seg[None, :, 1]) * ey)
        u = np.clip(u / (ex * ex + ey * ey), 0.0, 1.0)
        near_x.append(seg[None, :, 0] + u * ex)
        near_y.append(seg[None, :, 1] + u * ey)
    circ = smap.circles
    if circ.shape[0]:
        cx = pos[:, None, 0] - circ[None, :, 0]
        cy = pos[:, None, 1] - circ[None, :, 1]
        cd = np.hypot(cx, cy)
        cs = np.where(cd > 0.0, cd, 1.0)
        near_x.append(circ[None, :, 0] + circ[None, :, 2] * np.where(cd > 0.0, cx / cs, 1.0))
        near_y.append(circ[None, :, 1] + circ[None, :, 2] * np.where(cd > 0.0, cy / cs, 0.0))
    if not near_x:
        return np.zeros_like(pos)
    qx, qy = np.hstack(near_x), np.hstack(near_y)  # (H, W) nearest points
    wx, wy = pos[:, None, 0] - qx, pos[:, None, 1] - qy  # from the wall to the person
    dist = np.hypot(wx, wy)
    if circ.shape[0]:  # inside a circle obstacle the normal points outward of it
        inside = np.zeros_like(dist, dtype=bool)
        inside[:, seg.shape[0]:] = cd < circ[None, :, 2]
        wx, wy = np.where(inside, -wx, wx), np.where(inside, -wy, wy)
        dist = np.where(inside, -dist, dist)
    safe = np.where(np.abs(dist) > 0.0, np.abs(dist), 1.0)
    nx, ny = wx / safe, wy / safe
    # Helbing & Molnar measure from the person's centre (their pedestrians are points); the
    # body only matters for contact
    mag = p.wall_u0 / p.wall_r * np.exp(-np.maximum(dist, 0.0) / p.wall_r)
    mag += p.contact_k * np.maximum(rad[:, None] - dist, 0.0)
    mag = np.where(np.abs(dist) > 0.0, mag, 0.0)
    return np.stack([(mag * nx).sum(axis=1), (mag * ny).sum(axis=1)], axis=1)


def _checked(discs: Discs, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.asarray(discs.positions, dtype=np.float64).reshape(-1, 2)
    vel = np.asarray(discs.velocities, dtype=np.float64).reshape(-1, 2)
    rad = np.asarray(discs.radii, dtype=np.float64).reshape(-1)
    if not (pos.shape == vel.shape and rad.shape == (pos.shape[0],)):
        raise InvalidInputError(f"{what}: positions (N, 2), velocities (N, 2), radii (N,)")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(rad > 0.0)):
        raise InvalidInputError(f"{what}: positions and velocities finite, radii > 0")
    return pos, vel, rad
