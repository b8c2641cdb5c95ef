"""Perception of moving neighbours from the robot's own scans (deploy/docs/perception.md).

Public surface: :class:`PerceptionParams`, :class:`Perception` and its per-beam
output :class:`BeamMotion`. Pure: no I/O, no clock, no global state.
"""

from agent.perception.errors import (
    InvalidPerceptionInputError,
    InvalidPerceptionParamsError,
    PerceptionError,
)
from agent.perception.params import PerceptionParams, perception_params_from_mapping
from agent.perception.pipeline import BeamMotion, Perception, TrackSnapshot

__all__ = [
    "BeamMotion",
    "InvalidPerceptionInputError",
    "InvalidPerceptionParamsError",
    "Perception",
    "PerceptionError",
    "PerceptionParams",
    "TrackSnapshot",
    "perception_params_from_mapping",
]
