"""Errors of the mocap bridge."""

__all__ = ["MappingError", "MocapError"]


class MocapError(Exception):
    """Base class of mocap bridge errors."""


class MappingError(MocapError):
    """A ``--map NAME=ID`` entry is malformed or maps two bodies to one robot."""
