"""Multi-target tracking of body centres in the world frame (pure, deterministic).

Constant-velocity Kalman filter per track (state ``[x, y, vx, vy]`` m, m/s, world
frame; white-acceleration process noise), gated global-nearest-neighbour association
solved with scipy's Hungarian implementation, and a birth / confirmation / deletion
life cycle. The world frame is what compensates the robot's own motion: centres are
measured in the scan frame and moved into the world with the pose at the scan stamp
before they reach this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from agent.perception.params import PerceptionParams

__all__ = ["TrackTable", "Tracker", "associate", "cv_matrices", "cv_predict", "innovation_costs",
           "kf_update"]

#: cost given to gated-out pairs; any finite cost above every gate works
_FORBIDDEN = 1e9
#: EMA weight of a new radius fit (only clear, well-sampled views update the radius)
_RADIUS_ALPHA = 0.3


def cv_matrices(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition F (4, 4) and process noise Q (4, 4) of the constant-velocity model over
    dt (s) with white-acceleration spectral density q (m^2/s^3)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    qm = np.zeros((4, 4))
    qm[0, 0] = qm[1, 1] = q * dt ** 3 / 3.0
    qm[0, 2] = qm[2, 0] = qm[1, 3] = qm[3, 1] = q * dt ** 2 / 2.0
    qm[2, 2] = qm[3, 3] = q * dt
    return f, qm


def cv_predict(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity prediction over dt (s): x (T, 4), P (T, 4, 4); q (m^2/s^3)
    white-acceleration spectral density. Returns new arrays."""
    f, qm = cv_matrices(dt, q)
    return x @ f.T, f @ p @ f.T + qm


def kf_update(x: np.ndarray, p: np.ndarray, z: np.ndarray,
              var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position update: x (K, 4), P (K, 4, 4), z (K, 2) m, var (K,) m^2 isotropic noise.

    S = P_pp + var I is 2x2, inverted in closed form; P - K S K^T, symmetrised."""
    a = p[:, 0, 0] + var
    b = p[:, 0, 1]
    d = p[:, 1, 1] + var
    det = a * d - b * b
    s_inv = np.empty((p.shape[0], 2, 2))
    s_inv[:, 0, 0] = d
    s_inv[:, 1, 1] = a
    np.negative(b, out=s_inv[:, 0, 1])
    s_inv[:, 1, 0] = s_inv[:, 0, 1]
    s_inv /= det[:, None, None]
    gain = p[:, :, :2] @ s_inv  # (K, 4, 2) = P H^T S^-1
    x_new = x + np.einsum("kij,kj->ki", gain, z - x[:, :2])
    p_new = p - gain @ p[:, :2, :]  # K S K^T = K H P
    return x_new, 0.5 * (p_new + p_new.transpose(0, 2, 1))


def innovation_costs(x: np.ndarray, p: np.ndarray, z: np.ndarray,
                     var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances (T, C) and Euclidean distances (T, C) m between
    predicted track positions x (T, 4), P (T, 4, 4) and measurements z (C, 2), var (C,)."""
    yx = z[None, :, 0] - x[:, None, 0]  # (T, C)
    yy = z[None, :, 1] - x[:, None, 1]
    # S = P_pp + var I per pair; b is P_xy + 0 (as adding var times the identity gives)
    a = p[:, None, 0, 0] + var[None, :]
    b = p[:, None, 0, 1] + 0.0
    d = p[:, None, 1, 1] + var[None, :]
    det = a * d - b * b
    d2 = (d * yx * yx - 2.0 * b * yx * yy + a * yy * yy) / det
    return d2, np.hypot(yx, yy)


def associate(d2: np.ndarray, dist: np.ndarray, gate_chi2: float,
              gate_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows (tracks) and columns (measurements) of the gated minimum-cost assignment."""
    if d2.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ok = (d2 <= gate_chi2) & (dist <= gate_max)
    cost = np.where(ok, d2, _FORBIDDEN)
    rows, cols = linear_sum_assignment(cost)
    keep = ok[rows, cols]
    return rows[keep].astype(np.int64, copy=False), cols[keep].astype(np.int64, copy=False)


@dataclass
class TrackTable:
    """Every live track, one row each. ids (T,) int; x (T, 4) [m, m, m/s, m/s] world;
    P (T, 4, 4); radius (T,) m; radius_known (T,) bool (from a clear view); hits (T,)
    updates so far; misses (T,) scans in a row without one; last_update (T,) s;
    confirmed (T,) bool."""

    ids: np.ndarray
    x: np.ndarray
    p: np.ndarray
    radius: np.ndarray
    radius_known: np.ndarray
    hits: np.ndarray
    misses: np.ndarray
    last_update: np.ndarray
    confirmed: np.ndarray

    @classmethod
    def empty(cls) -> TrackTable:
        return cls(np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(0),
                   np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0, np.int64),
                   np.zeros(0), np.zeros(0, bool))

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def select(self, keep: np.ndarray) -> TrackTable:
        return TrackTable(self.ids[keep], self.x[keep], self.p[keep], self.radius[keep],
                          self.radius_known[keep], self.hits[keep], self.misses[keep],
                          self.last_update[keep], self.confirmed[keep])

    def append(self, other: TrackTable) -> TrackTable:
        return TrackTable(*(np.concatenate([getattr(self, f), getattr(other, f)])
                            for f in ("ids", "x", "p", "radius", "radius_known", "hits",
                                      "misses", "last_update", "confirmed")))


class Tracker:
    """Predict, associate, update, birth and delete: one :meth:`step` per scan."""

    def __init__(self, params: PerceptionParams) -> None:
        self._p = params
        self._q = params.accel_noise ** 2
        self.tracks = TrackTable.empty()
        self.stamp: float | None = None
        self._next_id = 0
        self._dt = math.nan
        self._f, self._qm = cv_matrices(0.0, self._q)

    def reset(self) -> None:
        self.tracks = TrackTable.empty()
        self.stamp = None

    def predict(self, stamp: float) -> None:
        """Move every track to stamp (s); forget all on a jump back or a long gap."""
        if self.stamp is not None:
            dt = stamp - self.stamp
            if dt < 0.0 or dt > self._p.max_dt_s:
                self.tracks = TrackTable.empty()
            elif dt > 0.0 and len(self.tracks):
                if dt != self._dt:  # scans come at a steady rate: reuse F and Q
                    self._dt, (self._f, self._qm) = dt, cv_matrices(dt, self._q)
                t = self.tracks
                t.x, t.p = t.x @ self._f.T, self._f @ t.p @ self._f.T + self._qm
        self.stamp = stamp

    def step(self, stamp: float, z: np.ndarray, var: np.ndarray, usable: np.ndarray,
             radii: np.ndarray, radius_clear: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """One scan of centre measurements; returns the track row of each (C,) or -1.

        z (C, 2) m world; var (C,) m^2; usable (C,) bool: may update or start a track;
        radii (C,) m fitted radius; radius_clear (C,) bool: that radius comes from a
        clear, well-sampled view; origin (2,) m world position of the sensor. z must be
        measured with the matched track's radius (the pipeline does): when a clear view
        revises a radius by dr, the track's centre moves dr away from the sensor with
        it, since the near surface, not the centre, is what was seen. Rows index
        :attr:`tracks` as it is after the call.
        """
        p = self._p
        self.predict(stamp)
        t = self.tracks
        n_c = z.shape[0]
        row_of = np.full(n_c, -1, dtype=np.int64)
        cand = usable.nonzero()[0]
        if len(t) and cand.size:
            d2, dist = innovation_costs(t.x, t.p, z[cand], var[cand])
            rows, cols = associate(d2, dist, p.gate_chi2, p.gate_max_m)
            cols = cand[cols]
            if rows.size:
                t.x[rows], t.p[rows] = kf_update(t.x[rows], t.p[rows], z[cols], var[cols])
                clear = radius_clear[cols]
                r_old = t.radius[rows]
                fresh = clear & ~t.radius_known[rows]
                blended = np.where(fresh, radii[cols],
                                   (1 - _RADIUS_ALPHA) * r_old + _RADIUS_ALPHA * radii[cols])
                r_new = np.where(clear, blended, r_old)
                away = t.x[rows, :2] - origin
                away /= np.maximum(np.hypot(away[:, 0], away[:, 1]), 1e-9)[:, None]
                t.x[rows, :2] += (r_new - r_old)[:, None] * away
                t.radius[rows] = r_new
                t.radius_known[rows] |= clear
                t.hits[rows] += 1
                t.last_update[rows] = stamp
                row_of[cols] = rows
        t.misses += 1
        t.misses[row_of[row_of >= 0]] = 0
        t.confirmed |= t.hits >= p.confirm_hits
        alive = np.where(t.confirmed, stamp - t.last_update <= p.confirmed_max_age_s,
                         t.misses <= p.tentative_max_misses)
        # rows shift when tracks die: remap before births are appended
        if np.count_nonzero(alive) != alive.shape[0]:
            new_index = np.cumsum(alive) - 1
            row_of = np.where(row_of >= 0, new_index[np.maximum(row_of, 0)], -1)
            t = t.select(alive)
        born = (usable & (row_of < 0)).nonzero()[0]
        if born.size:
            t = t.append(self._births(stamp, z[born], var[born], radii[born],
                                      radius_clear[born]))
            row_of[born] = len(t) - born.size + np.arange(born.size)
        self.tracks = t
        return row_of

    def _births(self, stamp: float, z: np.ndarray, var: np.ndarray, radii: np.ndarray,
                clear: np.ndarray) -> TrackTable:
        k = z.shape[0]
        ids = self._next_id + np.arange(k, dtype=np.int64)
        self._next_id += k
        x = np.concatenate([z, np.zeros((k, 2))], axis=1)
        pm = np.zeros((k, 4, 4))
        pm[:, 0, 0] = pm[:, 1, 1] = var
        pm[:, 2, 2] = pm[:, 3, 3] = self._p.init_speed_std ** 2
        return TrackTable(ids, x, pm, radii.astype(np.float64), clear.astype(bool),
                          np.ones(k, np.int64), np.zeros(k, np.int64), np.full(k, stamp),
                          np.full(k, self._p.confirm_hits <= 1))
