"""Exception types of the navigator core.

Every failure the core reports on bad input is one of these, so the node can
count and log by type instead of parsing messages.
"""

from __future__ import annotations

__all__ = [
    "InvalidGoalError",
    "InvalidParamsError",
    "InvalidPoseError",
    "InvalidScanError",
    "NavigatorError",
]


class NavigatorError(Exception):
    """Base class of every error raised by :mod:`agent`."""


class InvalidScanError(NavigatorError):
    """A scan that cannot be planned on: empty, mismatched lengths, too many invalid beams."""


class InvalidGoalError(NavigatorError):
    """A goal that is not a finite 2-vector."""


class InvalidPoseError(NavigatorError):
    """A pose that is not a finite ``[x, y, yaw]``."""


class InvalidParamsError(NavigatorError):
    """Gains or parameters that are inconsistent or outside the actuator limits."""
