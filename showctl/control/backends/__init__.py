"""Solver backends behind one interface, found through a registry.

``get_backend("highs")`` returns a ready backend; an unknown name or a backend whose package is
not installed raises :class:`~showctl.errors.BackendNotFound` with the install hint.
"""

from showctl.control.backends.base import BACKENDS, Backend, available_backends, get_backend

__all__ = ["BACKENDS", "Backend", "available_backends", "get_backend"]
