"""A small headless-Chromium driver for the ``browser`` tests: the DevTools protocol over
``--remote-debugging-pipe``.

Why this driver: it needs nothing but the distribution's ``chromium`` package and the standard
library — no chromedriver of a matching version, no WebSocket client, no port (the protocol
runs over two pipes, file descriptors 3 and 4 of the browser, NUL-terminated JSON messages), so
the test browser listens on no socket at all. It is the transport Puppeteer and Playwright use.

The browser runs with a fresh profile in a temporary directory, in its own session (so every
process it starts can be found and stopped by its id), and is stopped by its pid: ``Browser.close``
first, then SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FLAGS = (
    "--headless", "--remote-debugging-pipe", "--no-first-run", "--no-default-browser-check", "--disable-gpu",
    "--disable-dev-shm-usage", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--disable-extensions", "--disable-default-apps", "--mute-audio",
    "--disable-features=Translate,OptimizationHints,MediaRouter", "--metrics-recording-only",
)
"""Headless, over the pipe, with the browser's own background traffic (updates, sync, field
trials) turned off: the page's requests are the only ones the test looks at."""


class CdpError(RuntimeError):
    """The browser answered a command with an error, or did not answer in time."""


@dataclass
class PageRecord:
    """What one page did while it loaded.

    Attributes:
        requests: every URL the page requested (the document's included), in order.
        console_errors: console messages of level error and uncaught exceptions, as text.
        failed: requests that failed, with their error text.
    """

    requests: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


class Chromium:
    """One headless Chromium over the DevTools pipe. Use as a context manager."""

    def __init__(self, binary: str | Path, profile_dir: Path, timeout_s: float = 30.0) -> None:
        self.timeout_s = timeout_s
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()

        def child_fds() -> None:  # in the child, before exec: the pipes become fds 3 and 4
            a, b = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [str(binary), *FLAGS, f"--user-data-dir={profile_dir}", "about:blank"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses its sandbox as root
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, preexec_fn=child_fds, pass_fds=(3, 4),
                                     start_new_session=True)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self.pid = self.proc.pid
        self._next_id = 0
        self._replies: dict[int, queue.Queue] = {}
        self._lock = threading.Lock()
        self.events: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._stderr: list[bytes] = []
        threading.Thread(target=lambda: self._stderr.extend(self.proc.stderr), daemon=True).start()

    # --- the protocol -------------------------------------------------------------------------
    def _read(self) -> None:
        buf = b""
        with os.fdopen(self._from_browser, "rb", buffering=0) as f:
            while chunk := f.read(65536):
                buf += chunk
                *msgs, buf = buf.split(b"\0")
                for raw in msgs:
                    msg = json.loads(raw)
                    if "id" in msg:
                        with self._lock:
                            q = self._replies.get(msg["id"])
                        if q is not None:
                            q.put(msg)
                    else:
                        self.events.put(msg)

    def send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> dict[str, Any]:
        """Send a command and wait for its result (CdpError on an error or no answer)."""
        with self._lock:
            self._next_id += 1
            msg_id = self._next_id
            q: queue.Queue = queue.Queue()
            self._replies[msg_id] = q
        msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        try:
            reply = q.get(timeout=self.timeout_s)
        except queue.Empty:
            raise CdpError(f"no answer to {method} in {self.timeout_s:g} s") from None
        finally:
            with self._lock:
                self._replies.pop(msg_id, None)
        if "error" in reply:
            raise CdpError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    # --- a page ---------------------------------------------------------------------------------
    def open(self, url: str) -> tuple[str, PageRecord]:
        """Open ``url`` in a new tab and wait for its load event, recording its requests and
        console errors meanwhile. Returns the tab's session and the record."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Runtime", "Log", "Network", "Page"):
            self.send(f"{domain}.enable", session=session)
        record = PageRecord()
        self.send("Page.navigate", {"url": url}, session=session)
        while True:
            try:
                ev = self.events.get(timeout=self.timeout_s)
            except queue.Empty:
                raise CdpError(f"{url} did not load in {self.timeout_s:g} s") from None
            if ev.get("sessionId") != session:
                continue
            method, p = ev["method"], ev.get("params", {})
            if method == "Network.requestWillBeSent":
                record.requests.append(p["request"]["url"])
            elif method == "Network.loadingFailed":
                record.failed.append(f"{p.get('errorText')} ({p.get('requestId')})")
            elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                record.console_errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
            elif method == "Runtime.exceptionThrown":
                record.console_errors.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
                record.console_errors.append(f"{p['entry'].get('source')}: {p['entry'].get('text')} {p['entry'].get('url', '')}")
            elif method == "Page.loadEventFired":
                break
        return session, record

    def evaluate(self, session: str, expression: str) -> Any:
        """The JSON value of a JavaScript expression in the tab."""
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True},
                        session=session)
        if "exceptionDetails" in res:
            raise CdpError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def drain(self, session: str, record: PageRecord) -> None:
        """Add the events that arrived after the load to the record (a late request, an error)."""
        while True:
            try:
                ev = self.events.get_nowait()
            except queue.Empty:
                return
            if ev.get("sessionId") != session:
                continue
            p = ev.get("params", {})
            if ev["method"] == "Network.requestWillBeSent":
                record.requests.append(p["request"]["url"])
            elif ev["method"] in ("Runtime.exceptionThrown",) or (
                    ev["method"] == "Log.entryAdded" and p["entry"].get("level") == "error") or (
                    ev["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert")):
                record.console_errors.append(json.dumps(p)[:500])

    # --- stopping -------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the browser by its pid (Browser.close, then SIGTERM, then SIGKILL), then any
        process of its session still running, by theirs."""
        try:
            if self.proc.poll() is None:
                try:
                    self.send("Browser.close")
                except (CdpError, OSError):
                    pass
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.kill(self.pid, signal.SIGTERM)
                    try:
                        self.proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        os.kill(self.pid, signal.SIGKILL)
                        self.proc.wait(timeout=10)
        finally:
            for pid in session_processes(self.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            try:
                os.close(self._to_browser)
            except OSError:
                pass

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def session_processes(sid: int) -> list[int]:
    """Ids of the running processes of session ``sid`` (Linux /proc; empty elsewhere)."""
    out = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if len(fields) > 3 and int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(entry.name))
    return out
