"""External programs the full test command requires (SITL, Chromium): missing, a test skips with
the reason — except under the variable the README's full command sets, where it fails."""

import os

import pytest


def required(found, env_var: str, what: str, how: str):
    """``found`` (a path), else a skip saying ``what`` is missing and ``how`` to get it, or a
    failure when ``env_var`` is ``1``."""
    if found is None:
        if os.environ.get(env_var) == "1":
            pytest.fail(f"{env_var}=1 but {what}: {how}")
        pytest.skip(f"{what} ({how})")
    return found
