"""Processes in tests: alive or not, by pid (tests stop what they start by pid, never by name)."""

import os


def alive(pid: int) -> bool:
    """True while process ``pid`` exists (a zombie counts: it is not reaped by the test)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
