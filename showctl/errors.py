"""One exception tree for showctl.

Every error showctl raises on purpose derives from :class:`ShowctlError`. Errors that describe
bad user input carry a hint that says how to fix it; the CLI prints ``message`` and ``hint`` and
exits with code 2, without a traceback.
"""

from __future__ import annotations


class ShowctlError(Exception):
    """Root of all showctl errors.

    Args:
        message: what went wrong, in one sentence.
        hint: how to fix it (optional).
    """

    exit_code: int = 2

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        if self.hint:
            return f"{self.message}\n  hint: {self.hint}"
        return self.message


class ConfigError(ShowctlError, ValueError):
    """A configuration value (profile, preset, option) is invalid."""


class ShowError(ShowctlError, ValueError):
    """A show file is invalid; points to the file, line and column of the offending node.

    Args:
        message: what is wrong.
        file: path of the show file (or ``"<string>"``).
        line: 1-based line, or None when unknown.
        column: 1-based column, or None when unknown.
        hint: how to fix it.
    """

    def __init__(
        self,
        message: str,
        file: str | None = None,
        line: int | None = None,
        column: int | None = None,
        hint: str | None = None,
    ) -> None:
        super().__init__(message, hint)
        self.file = file
        self.line = line
        self.column = column

    @property
    def location(self) -> str:
        """``file:line:column`` with the parts that are known."""
        parts = [self.file or "<show>"]
        if self.line is not None:
            parts.append(str(self.line))
            if self.column is not None:
                parts.append(str(self.column))
        return ":".join(parts)

    def __str__(self) -> str:
        text = f"{self.location}: {self.message}"
        if self.hint:
            text += f"\n  hint: {self.hint}"
        return text


class ShapeError(ShowctlError, ValueError):
    """A programming error: arrays of the wrong shape or inconsistent batch sizes."""

    exit_code = 3


class BackendNotFound(ShowctlError, LookupError):
    """A solver (or other) backend is unknown or its package is not installed."""


class SolverError(ShowctlError, RuntimeError):
    """A solver backend failed in a way the caller must know about (never raised in flight)."""


class FleetError(ShowctlError, RuntimeError):
    """A fleet backend could not connect, arm or talk to its drones."""


class LogError(ShowctlError, ValueError):
    """A flight log cannot be read or written."""
