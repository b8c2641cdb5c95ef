"""Exception types of the contract package.

Every failure raised on purpose by :mod:`schemas` is a :class:`SchemaError`, so callers at a
trust boundary can catch one type. :class:`DecodeError` carries a machine-readable ``reason``
(what an agent counts in ``AgentStatus.rejected``); :class:`ScenarioError` names the file and
the offending key path. :class:`UsageError` is a command line (or a file it names) that
cannot start a command: ``insetnav`` prints it and exits 2.
"""

from __future__ import annotations

from typing import Final, Literal

__all__ = ["DECODE_REASONS", "DecodeError", "DecodeReason", "ScenarioError", "SchemaError",
           "UsageError"]

DecodeReason = Literal["size", "malformed", "wrong_type", "wrong_version", "invalid"]

#: every value :attr:`DecodeError.reason` can take
DECODE_REASONS: Final[tuple[DecodeReason, ...]] = (
    "size", "malformed", "wrong_type", "wrong_version", "invalid",
)


class SchemaError(ValueError):
    """A value violates the contract (bad id, bad key, bad message, bad config)."""


class DecodeError(SchemaError):
    """A payload could not be turned into the expected message.

    ``reason`` is one of :data:`DECODE_REASONS`; ``detail`` is a short human-readable
    explanation, also part of ``str(err)``.
    """

    def __init__(self, reason: DecodeReason, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason: DecodeReason = reason
        self.detail: str = detail


class ScenarioError(SchemaError):
    """A scenario file or mapping is invalid; the message names the source and key path."""

    def __init__(self, source: str, path: str, problem: str) -> None:
        where = f"{source}: {path}: " if path else f"{source}: "
        super().__init__(f"{where}{problem}")
        self.source: str = source
        self.path: str = path
        self.problem: str = problem


class UsageError(SchemaError):
    """Bad arguments, or a bad scenario, parameter or config file they name; nothing started.

    Raised with the message alone by a subcommand's ``run(args)``: ``insetnav``'s entry point
    (``deploy.cli.main``) prints ``insetnav COMMAND: message`` on stderr and exits 2.
    ``command`` replaces COMMAND (e.g. ``"bench suite --merge"``; ``insetnav bench NAME``
    fills in ``"bench NAME"``); ``bare`` prints the message alone, without the prefix.
    """

    def __init__(self, message: str, *, command: str | None = None, bare: bool = False) -> None:
        super().__init__(message)
        self.command: str | None = command
        self.bare: bool = bare

