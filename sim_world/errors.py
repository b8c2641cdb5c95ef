"""Exception types of sim_world.

Every error raised on purpose by this package derives from :class:`SimError`, so
the node can tell a bad scenario or a bad request from a programming error.
"""

from __future__ import annotations

__all__ = [
    "DuplicateBodyError",
    "InvalidInputError",
    "SimError",
    "UnknownBodyError",
    "WorldConfigError",
]


class SimError(Exception):
    """Base class of every sim_world error."""


class WorldConfigError(SimError):
    """The world, a body, the sensor or a rate is configured inconsistently."""


class UnknownBodyError(SimError, KeyError):
    """A body id that is not in the world."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown body"


class DuplicateBodyError(SimError):
    """A body id that is already in the world."""


class InvalidInputError(SimError, ValueError):
    """An array handed to a pure function has the wrong shape or non-finite values."""
