"""Fault injection settings: a scenario's ``[faults]`` table, or ``insetnav up --faults FILE``.

Faults act at the edges, where they happen in a real lab, never inside the agent: the LiDAR
driver and its link (``[faults.scan]``: lost, late, duplicated, reordered, noisy scans,
spurious returns) and the motion-capture system (``[faults.pose]``: late, duplicated,
reordered frames, bodies occluded for a while, two bodies' labels swapped, a body
teleported for one frame, the mocap clock offset from the robots' clocks). sim_world applies
them (:mod:`sim_world.inject`) to what it publishes; the mocap bridge and the agents see
only the faulty stream.

Probabilities are per message (per scan of a robot, per mocap frame) unless named ``*_hz``
(events per second). All times in s, distances in m. Every field defaults to "no fault".
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from schemas.errors import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["FaultConfig", "PoseFaults", "ScanFaults", "faults_from_mapping", "load_faults"]

Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Seconds = Annotated[float, Field(ge=0.0, le=60.0, allow_inf_nan=False)]
Rate = Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]
Metres = Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]


class _Faults(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ScanFaults(_Faults):
    """Faults of every robot's LiDAR stream (or only of ``robots``, when given)."""

    loss: Probability = 0.0  #: a scan is lost
    burst_hz: Rate = 0.0  #: lossy bursts start at this rate per robot (Poisson)
    burst_s: Seconds = 0.0  #: and lose every scan for this long
    delay_s: Seconds = 0.0  #: every scan arrives this late
    jitter_s: Seconds = 0.0  #: plus a uniform extra delay in [0, jitter_s]
    duplicate: Probability = 0.0  #: a scan arrives twice
    reorder: Probability = 0.0  #: a scan is held back and arrives after the next one
    noise_std: Metres = 0.0  #: extra Gaussian range noise on every return
    spurious: Probability = 0.0  #: a beam reads a random range in [range_min, range_max]
    robots: list[str] = []  #: robot ids affected; empty: all

    def active(self) -> bool:
        return any((self.loss, self.burst_hz and self.burst_s, self.delay_s, self.jitter_s,
                    self.duplicate, self.reorder, self.noise_std, self.spurious))


class PoseFaults(_Faults):
    """Faults of the mocap stream (the frame of all bodies, as a Vicon sends it)."""

    delay_s: Seconds = 0.0  #: every frame arrives this late
    jitter_s: Seconds = 0.0  #: plus a uniform extra delay in [0, jitter_s]
    duplicate: Probability = 0.0  #: a frame arrives twice
    reorder: Probability = 0.0  #: a frame is held back and arrives after the next one
    dropout_hz: Rate = 0.0  #: a body becomes occluded at this rate (Poisson, per body)
    dropout_s: Seconds = 0.0  #: for this long
    swap: Probability = 0.0  #: two bodies' labels are swapped in a frame
    teleport: Probability = 0.0  #: one body jumps by ``teleport_m`` in a frame
    teleport_m: Metres = 1.0
    clock_skew_s: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)] = 0.0
    bodies: list[str] = []  #: body names affected by dropout/swap/teleport; empty: all

    def active(self) -> bool:
        return any((self.delay_s, self.jitter_s, self.duplicate, self.reorder,
                    self.dropout_hz and self.dropout_s, self.swap, self.teleport,
                    self.clock_skew_s))


class FaultConfig(_Faults):
    """The ``[faults]`` table. ``seed`` (default: the scenario seed) drives every draw."""

    seed: Annotated[int, Field(ge=0)] | None = None
    scan: ScanFaults = ScanFaults()
    pose: PoseFaults = PoseFaults()

    def active(self) -> bool:
        return self.scan.active() or self.pose.active()


def faults_from_mapping(data: Mapping[str, Any], *, source: str = "<mapping>") -> FaultConfig:
    """Validate a ``[faults]`` table (the file's top level) or raise :class:`ScenarioError`."""
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "", f"expected a table, got {type(data).__name__}")
    try:
        return FaultConfig.model_validate(dict(data))
    except ValidationError as err:
        first = err.errors(include_url=False)[0]
        path = ".".join(str(p) for p in first["loc"])
        problem = "unknown key" if first["type"] == "extra_forbidden" else first["msg"]
        raise ScenarioError(source, f"[faults].{path}", problem) from None


def load_faults(path: str | Path) -> FaultConfig:
    """Read a fault file: either a bare fault table or one under ``[faults]``."""
    source = str(path)
    try:
        data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "", f"cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"TOML syntax error: {exc}") from None
    if set(data) == {"faults"}:
        data = data["faults"]
    return faults_from_mapping(data, source=source)
