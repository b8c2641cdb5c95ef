"""Exception types of the perception core (subclasses of the navigator's base error)."""

from __future__ import annotations

from agent.errors import InvalidParamsError, NavigatorError

__all__ = ["InvalidPerceptionInputError", "InvalidPerceptionParamsError", "PerceptionError"]


class PerceptionError(NavigatorError):
    """Base class of every error raised by :mod:`agent.perception`."""


class InvalidPerceptionParamsError(PerceptionError, InvalidParamsError):
    """Perception parameters that fail validation (the message names the key)."""


class InvalidPerceptionInputError(PerceptionError):
    """ranges/angles/pose/stamp that cannot be processed (shape, non-finite, time going back)."""
