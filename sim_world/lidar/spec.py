"""The LiDAR's beam layout and sensor model, and what a scan precomputes from them and the map.

Plain data with no ray casting, so that every other LiDAR module can import it:
:mod:`sim_world.lidar.cast` casts, :mod:`sim_world.lidar.prune` selects what each beam can
hit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from sim_world.errors import WorldConfigError
from sim_world.geometry import StaticMap

__all__ = ["ANGLE_PAD", "SPINS", "LidarSpec", "ScanGeometry", "Spin"]

_TWO_PI = 2.0 * math.pi
#: the ways a LiDAR can turn, seen from above: counter-clockwise (its beams measured in their
#: counter-clockwise order) or clockwise (against it)
Spin = Literal["ccw", "cw"]
SPINS: tuple[Spin, ...] = get_args(Spin)
# beams within this angle (rad) outside a primitive's exact interval are still intersected;
# rounding moves a grazing hit by far less (< 1e-9 rad once the near-sensor case is excluded)
ANGLE_PAD = 1e-6
# noisy returns this many sigma beyond range_max are treated as never reading under it
_NOISE_SIGMAS = 12.0


@dataclass(frozen=True)
class LidarSpec:
    """Beam layout and sensor model.

    beams: number of beams >= 1; range_min, range_max: m, 0 <= range_min < range_max;
    fov: rad in (0, 2 pi]; noise_std: m, Gaussian noise on returns; dropout: probability
    that a beam reads NaN. sweep_time: s >= 0, the time one scan takes (a rotating LiDAR: one
    turn, its scan period); 0: every beam at the stamp. spin: "ccw" or "cw", the way the
    LiDAR turns; the beams are listed counter-clockwise either way, so "ccw" measures them in
    list order (beam b of a scan stamped t at ``t - (beams - 1 - b) * time_increment``) and
    "cw" against it (at ``t - b * |time_increment|``, ``time_increment < 0``), as insetnav's
    ``LaserScan`` tells them (:mod:`sim_world.lidar.sweep`).
    """

    beams: int
    range_min: float
    range_max: float
    fov: float = _TWO_PI
    noise_std: float = 0.0
    dropout: float = 0.0
    sweep_time: float = 0.0
    spin: Spin = "ccw"

    def __post_init__(self) -> None:
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or self.beams < 1:
            raise WorldConfigError(f"lidar beams must be an integer >= 1, got {self.beams!r}")
        if not (math.isfinite(self.range_min) and math.isfinite(self.range_max)):
            raise WorldConfigError("lidar range_min and range_max must be finite")
        if not 0.0 <= self.range_min < self.range_max:
            raise WorldConfigError(
                f"lidar needs 0 <= range_min < range_max, got {self.range_min}, {self.range_max}"
            )
        if not (math.isfinite(self.fov) and 0.0 < self.fov <= _TWO_PI + 1e-9):
            raise WorldConfigError(f"lidar fov must be in (0, 2 pi], got {self.fov}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise WorldConfigError(f"lidar noise_std must be >= 0, got {self.noise_std}")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout <= 1.0):
            raise WorldConfigError(f"lidar dropout must be in [0, 1], got {self.dropout}")
        if not (math.isfinite(self.sweep_time) and self.sweep_time >= 0.0):
            raise WorldConfigError(f"lidar sweep_time must be >= 0, got {self.sweep_time}")
        if self.spin not in SPINS:
            raise WorldConfigError(f"lidar spin must be one of {SPINS}, got {self.spin!r}")

    @property
    def full_turn(self) -> bool:
        return self.fov >= _TWO_PI - 1e-9

    @property
    def angle_min(self) -> float:
        """rad, first beam relative to the body's x axis."""
        return -math.pi if self.full_turn else -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        """rad between beams; a full turn does not repeat the first beam."""
        if self.full_turn:
            return _TWO_PI / self.beams
        return self.fov / (self.beams - 1) if self.beams > 1 else 0.0

    @property
    def time_increment(self) -> float:
        """s between consecutive beams, signed as ``LaserScan.time_increment``: sweep_time /
        beams, negative for a clockwise spin (0 for an instant scan)."""
        step = self.sweep_time / self.beams
        return 0.0 - step if self.spin == "cw" else step  # not -step: an instant scan is +0.0

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.beams - 1) * self.angle_increment

    def angles(self) -> np.ndarray:
        """(B,) beam angles in rad relative to the body's yaw."""
        return self.angle_min + np.arange(self.beams, dtype=np.float64) * self.angle_increment


@dataclass(frozen=True, eq=False)
class ScanGeometry:
    """What a scan needs that changes only with the beam layout or the static map.

    Build it with :meth:`build`; :meth:`fits` tells whether it was built for a given
    (spec, map) pair (by identity: both are frozen), so a caller can keep one across calls.
    """

    spec: LidarSpec
    smap: StaticMap
    angles: np.ndarray  # (B,) rad, spec.angles()
    beams: int
    inc: float  # rad between beams; 1.0 with a single beam (every pair takes every beam)
    single: bool
    off0: float  # angle_min + ANGLE_PAD
    pad2: float  # 2 ANGLE_PAD
    cutoff: float  # m, range_max + 12 noise sigmas
    map_abs: float  # max |coordinate| of the map's circles (x, y) and segments
    circles: np.ndarray  # (C, 3)
    sx: np.ndarray  # (S,) segment start x, y, edge x, y, edge squared length, length
    sy: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    e2: np.ndarray
    elen: np.ndarray

    @classmethod
    def build(cls, spec: LidarSpec, smap: StaticMap) -> ScanGeometry:
        segs = smap.segments
        ex = segs[:, 2] - segs[:, 0]
        ey = segs[:, 3] - segs[:, 1]
        map_abs = max(_max_abs(smap.circles[:, :2]), _max_abs(segs))
        inc = spec.angle_increment
        sx, sy, e2, elen = segs[:, 0].copy(), segs[:, 1].copy(), ex * ex + ey * ey, np.hypot(ex, ey)
        return cls(spec=spec, smap=smap, angles=spec.angles(), beams=spec.beams,
                   inc=inc if inc > 0.0 else 1.0, single=not inc > 0.0,
                   off0=spec.angle_min + ANGLE_PAD, pad2=2.0 * ANGLE_PAD,
                   cutoff=spec.range_max + _NOISE_SIGMAS * spec.noise_std, map_abs=map_abs,
                   circles=smap.circles, sx=sx, sy=sy, ex=ex, ey=ey, e2=e2, elen=elen)

    def fits(self, spec: LidarSpec, smap: StaticMap) -> bool:
        return self.spec is spec and self.smap is smap


def _max_abs(a: np.ndarray) -> float:
    return float(np.maximum.reduce(np.abs(a), axis=None)) if a.size else 0.0
