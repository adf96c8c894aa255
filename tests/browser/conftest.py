"""Real headless Chromium for the ``browser`` tests (the distribution's ``chromium`` package).

The binary is ``$SHOWCTL_CHROMIUM``, else ``chromium`` (or ``chromium-browser``) on the PATH.
Without it the tests skip with the reason, except under ``SHOWCTL_REQUIRE_BROWSER=1``, where a
missing browser is a failure (as ``SHOWCTL_REQUIRE_SITL=1`` does for the SITL binary).
"""

from __future__ import annotations

import os
import shutil

import pytest

from tests.browser.cdp import Chromium, session_processes
from tests.required import required


def chromium_binary() -> str:
    binary = os.environ.get("SHOWCTL_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    return required(binary, "SHOWCTL_REQUIRE_BROWSER", "no Chromium",
                    "`apt-get install -y --no-install-recommends chromium`, or set $SHOWCTL_CHROMIUM")


@pytest.fixture
def chromium(tmp_path):
    """A headless Chromium with a fresh profile in a temporary directory, stopped by its pid after the test."""
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    browser = Chromium(chromium_binary(), profile)
    try:
        yield browser
    finally:
        browser.close()
        assert browser.proc.poll() is not None, f"Chromium (pid {browser.pid}) still running"
        assert session_processes(browser.pid) == [], f"Chromium's processes still running: {session_processes(browser.pid)}"
