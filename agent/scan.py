"""Scan preprocessing: REP-117 ranges and per-beam velocities to measurement points.

Rules (deploy/docs/navigator.md section 2): ``+inf`` or a reading beyond ``range_max`` is a
static sensing-limit point at ``range_max`` (the set must stay inside what was
sensed); ``-inf`` or a reading below ``range_min`` is an obstacle at
``range_min``; NaN and negative finite readings are invalid and dropped, and a
scan with more than ``max_invalid_fraction`` invalid beams is rejected.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from agent.errors import InvalidScanError
from agent.params import NavigatorParams
from agent.perception.pipeline import TrackSnapshot
from schemas.angles import wrap_angle

__all__ = ["MAX_BEAMS", "MeasurementSet", "ScanInput", "beam_labels", "measurement_points",
           "with_static_points"]

#: refuse absurd scans outright rather than allocate (directions x points) arrays
MAX_BEAMS = 100_000


@dataclass(frozen=True)
class ScanInput:
    """One LiDAR scan in the robot's scan frame (origin at the robot centre, x forward).

    ranges (B,) m with REP-117 values; velocities (B, 2) m/s over ground of the
    body each beam hit (None: all static); moving (B,) bool marks points on moving
    bodies (default ``|v| > 0``); unconfirmed (B,) bool marks points of tracks whose
    velocity is not trusted yet (always handled with the worst-case rule); bodies (B,) bool
    marks points on compact tracked bodies, moving or not (not walls or structure);
    tracks: the perception's live tracks (world frame) when this scan was perceived, for the
    baselines that reason about neighbours rather than points (None: no perception);
    beam_angles: (B,) rad, every beam's own angle in the scan frame, overriding
    ``angle_min + b * angle_increment`` (a de-skewed scan, :mod:`agent.deskew`: slightly uneven
    spacing; None: the regular layout).
    """

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    velocities: np.ndarray | None = None
    moving: np.ndarray | None = None
    unconfirmed: np.ndarray | None = None
    bodies: np.ndarray | None = None
    tracks: TrackSnapshot | None = None
    beam_angles: np.ndarray | None = None

    def angles(self) -> np.ndarray:
        """Beam angles (B,) rad in the scan frame, wrapped to (-pi, pi] (read-only)."""
        if self.beam_angles is not None:
            return self._own_basis[0]
        n = np.asarray(self.ranges).shape[0] if np.ndim(self.ranges) == 1 else 0
        return _beam_angles(n, float(self.angle_min), float(self.angle_increment))

    def basis(self) -> np.ndarray:
        """(B, 3) rows ``[cos, sin, 1]`` of :meth:`angles` (read-only, once per layout)."""
        if self.beam_angles is not None:
            return self._own_basis[1]
        n = np.asarray(self.ranges).shape[0] if np.ndim(self.ranges) == 1 else 0
        return _beam_basis(n, float(self.angle_min), float(self.angle_increment))

    @functools.cached_property
    def _own_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`angles` and :meth:`basis` of ``beam_angles``, once per scan (the dataclass is
        frozen, so they cannot go stale)."""
        try:
            a = np.array(self.beam_angles, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InvalidScanError(f"beam_angles are not numeric: {err}") from None
        n = np.asarray(self.ranges).shape[0] if np.ndim(self.ranges) == 1 else 0
        if a.shape != (n,) or np.count_nonzero(np.isfinite(a)) != n:
            raise InvalidScanError(f"beam_angles must be {n} finite angles, got shape {a.shape}")
        outside = (a <= -math.pi) | (a > math.pi)  # angles already wrapped stay as they are
        a[outside] = wrap_angle(a[outside])
        out = np.empty((n, 3))
        np.cos(a, out=out[:, 0])
        np.sin(a, out=out[:, 1])
        out[:, 2] = 1.0
        a.flags.writeable = False
        out.flags.writeable = False
        return a, out


@functools.lru_cache(maxsize=8)
def _beam_angles(n: int, angle_min: float, angle_increment: float) -> np.ndarray:
    """A LiDAR's beam angles are the same scan after scan: computed once per layout."""
    a = angle_min + angle_increment * np.arange(n, dtype=float)
    out = wrap_angle(a)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _beam_basis(n: int, angle_min: float, angle_increment: float) -> np.ndarray:
    a = _beam_angles(n, angle_min, angle_increment)
    out = np.empty((n, 3))
    np.cos(a, out=out[:, 0])
    np.sin(a, out=out[:, 1])
    out[:, 2] = 1.0
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class MeasurementSet:
    """Measurement tuples (rho_m, theta_m, v_m) as Cartesian points in the scan frame.

    points (M, 2) m; velocities (M, 2) m/s over ground; moving (M,) bool;
    unconfirmed (M,) bool; bodies (M,) bool. Sensing-limit points are static with zero
    velocity.
    """

    points: np.ndarray
    velocities: np.ndarray
    moving: np.ndarray
    unconfirmed: np.ndarray
    bodies: np.ndarray | None = None


def _beam_flags(name: str, value: np.ndarray | None, n: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise InvalidScanError(f"{name} has shape {arr.shape}, expected ({n},) like ranges")
    return arr.astype(bool)


def beam_labels(scan: ScanInput,
                n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per beam of a scan of ``n`` beams: velocities (n, 2) m/s (zero without), and moving,
    unconfirmed and bodies (n,) bool; moving defaults to a non-zero velocity, the others to
    False. Raises :class:`InvalidScanError` on a shape that is not the ranges' or a
    non-finite velocity."""
    if scan.velocities is None:
        vel = np.zeros((n, 2))
    else:
        vel = np.asarray(scan.velocities, dtype=float)
        if vel.shape != (n, 2):
            raise InvalidScanError(f"velocities have shape {vel.shape}, expected ({n}, 2)")
        if np.count_nonzero(np.isfinite(vel)) != vel.size:
            raise InvalidScanError("velocities must be finite")
    moving = _beam_flags("moving", scan.moving, n)
    if moving is None:
        moving = np.any(vel != 0.0, axis=1)
    unconfirmed = _beam_flags("unconfirmed", scan.unconfirmed, n)
    if unconfirmed is None:
        unconfirmed = np.zeros(n, dtype=bool)
    bodies = _beam_flags("bodies", scan.bodies, n)
    if bodies is None:
        bodies = np.zeros(n, dtype=bool)
    return vel, moving, unconfirmed, bodies


def measurement_points(scan: ScanInput, params: NavigatorParams) -> MeasurementSet:
    """Apply the no-return / too-close / invalid rules; raise :class:`InvalidScanError`."""
    try:
        ranges = np.asarray(scan.ranges, dtype=float)
    except (TypeError, ValueError) as err:
        raise InvalidScanError(f"ranges are not numeric: {err}") from None
    if ranges.ndim != 1 or ranges.shape[0] == 0:
        raise InvalidScanError(f"ranges must be a non-empty 1-D array, got shape {ranges.shape}")
    n = ranges.shape[0]
    if n > MAX_BEAMS:
        raise InvalidScanError(f"scan has {n} beams, more than {MAX_BEAMS}")
    if not (math.isfinite(scan.angle_min) and math.isfinite(scan.angle_increment)):
        raise InvalidScanError("angle_min and angle_increment must be finite")
    if scan.angle_increment == 0.0 and n > 1:
        raise InvalidScanError("angle_increment is zero for a scan with several beams")
    if scan.beam_angles is not None:
        scan.angles()  # raises InvalidScanError on a malformed per-beam layout

    vel, moving, unconfirmed, bodies = beam_labels(scan, n)

    invalid = np.isnan(ranges) | (np.isfinite(ranges) & (ranges < 0.0))
    n_invalid = int(np.count_nonzero(invalid))
    if n_invalid > params.max_invalid_fraction * n or n_invalid == n:
        raise InvalidScanError(
            f"{n_invalid} of {n} beams invalid (NaN or negative), "
            f"more than max_invalid_fraction = {params.max_invalid_fraction}"
        )
    valid = ~invalid
    no_return = valid & (ranges > params.range_max)  # includes +inf
    known = ranges if n_invalid == 0 else np.where(valid, ranges, params.range_max)
    rho = np.minimum(np.maximum(known, params.range_min), params.range_max)
    if np.count_nonzero(no_return):
        # sensing-limit points are where sensing ended, not bodies: static
        moving = moving & ~no_return
        unconfirmed = unconfirmed & ~no_return
        bodies = bodies & ~no_return
    vel = np.where(moving[:, None], vel, 0.0)

    unit = scan.basis()
    pts = np.empty((n, 2))
    np.multiply(rho, unit[:, 0], out=pts[:, 0])
    np.multiply(rho, unit[:, 1], out=pts[:, 1])
    if n_invalid == 0:  # the usual scan: nothing to drop
        return MeasurementSet(points=pts, velocities=vel, moving=moving,
                              unconfirmed=unconfirmed, bodies=bodies)
    return MeasurementSet(
        points=pts[valid],
        velocities=vel[valid],
        moving=moving[valid],
        unconfirmed=unconfirmed[valid],
        bodies=bodies[valid],
    )


def with_static_points(ms: MeasurementSet, points: np.ndarray) -> MeasurementSet:
    """``ms`` and ``points`` (K, 2) m in the scan frame, the latter static (zero velocity,
    not moving, not unconfirmed, not a body): what a static map knows beside the scan."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return ms
    if not np.isfinite(pts).all():
        raise InvalidScanError("static points must be finite")
    k = pts.shape[0]
    no = np.zeros(k, dtype=bool)
    bodies = None if ms.bodies is None else np.concatenate([ms.bodies, no])
    return MeasurementSet(points=np.concatenate([ms.points, pts]),
                          velocities=np.concatenate([ms.velocities, np.zeros((k, 2))]),
                          moving=np.concatenate([ms.moving, no]),
                          unconfirmed=np.concatenate([ms.unconfirmed, no]), bodies=bodies)
