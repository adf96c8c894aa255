"""The security package's errors (rooted in :class:`~showctl.errors.ShowctlError`)."""

from __future__ import annotations

from showctl.errors import ShowctlError


class SecurityError(ShowctlError):
    """Something about keys, certificates or signed messages stops a run before it starts."""


class KeyringError(SecurityError, ValueError):
    """A key directory is missing, incomplete, unreadable or too open (its message names the
    file; the hint says how to fix it, e.g. ``chmod 600`` or ``showctl keys make``)."""
