"""The operator's keys: what each key means, and where keys come from.

Keys (:class:`KeyInterpreter`)::

    h        hold all (hover in place)            r   resume (rejoin at a bounded speed)
    l        land all (in place, via the LPs)     q   quit = land all, exit when all are down
    0-9      select a drone by its number (type more digits for ≥ 10), then h / r / l / ! apply to it
    Esc      clear the selection
    !        emergency stop (cuts motors) — asks for confirmation: a second ! or y; any other key cancels
    Ctrl-C   like q

Key sources have one method, ``poll(t_s) -> list[str]`` (the keys that arrived since the last
poll): :class:`TerminalKeys` reads the terminal in cbreak mode in a thread; :class:`ScriptedKeys`
plays keys at given show times (tests, rehearsals).
"""

from __future__ import annotations

import os
import queue
import sys
import threading
from collections.abc import Iterable, Sequence

from showctl.runtime.fly import OperatorAction

HELP = "h hold · r resume · l land · 0-9 select drone · ! stop (confirm) · q land & quit"


class KeyInterpreter:
    """Turns keystrokes into :class:`OperatorAction` values (pure, no I/O).

    Args:
        drone_names: the show's drones (numbers index this list).
    """

    def __init__(self, drone_names: Sequence[str]) -> None:
        self.names = tuple(drone_names)
        self._digits = ""
        self._stop_armed = False
        self.prompt = HELP

    @property
    def selected(self) -> int | None:
        if not self._digits:
            return None
        i = int(self._digits)
        return i if i < len(self.names) else None

    def _target(self) -> tuple[int, ...] | None:
        sel = self.selected
        self._digits = ""
        return None if sel is None else (sel,)

    def _who(self, target: tuple[int, ...] | None) -> str:
        return "all drones" if target is None else self.names[target[0]]

    def feed(self, ch: str) -> list[OperatorAction]:
        """One key in, zero or more actions out; ``prompt`` says what the key did."""
        if self._stop_armed:
            self._stop_armed = False
            if ch in ("!", "y", "Y"):
                target = self._target()
                self.prompt = f"EMERGENCY STOP sent to {self._who(target)}"
                return [OperatorAction("stop", target)]
            self.prompt = "emergency stop cancelled · " + HELP
            if ch not in ("q", "\x03"):
                return []
        if ch in ("q", "Q", "\x03"):
            self._digits = ""
            self.prompt = "landing everyone; exits when all are down (!! = emergency stop)"
            return [OperatorAction("quit")]
        if ch.isdigit():
            self._digits = (self._digits + ch)[-3:]
            if self.selected is None:
                self.prompt = f"no drone {self._digits} (0…{len(self.names) - 1}); Esc clears"
            else:
                self.prompt = f"selected {self.selected} {self.names[self.selected]}: h hold · r resume · l land · ! stop"
            return []
        if ch == "\x1b":
            self._digits = ""
            self.prompt = HELP
            return []
        kinds = {"h": "hold", "r": "resume", "l": "land"}
        if ch.lower() in kinds:
            target = self._target()
            kind = kinds[ch.lower()]
            self.prompt = f"{kind} {self._who(target)} · " + HELP
            return [OperatorAction(kind, target)]  # type: ignore[arg-type]
        if ch == "!":
            self._stop_armed = True
            who = "all drones" if self.selected is None else self.names[self.selected]
            self.prompt = f"EMERGENCY STOP {who}: motors cut, they FALL. Press ! or y to confirm, any other key cancels"
            return []
        return []


class ScriptedKeys:
    """Keys played at given show times: ``[(t_s, "h"), (t_s, "r"), ...]``."""

    def __init__(self, script: Iterable[tuple[float, str]]) -> None:
        self._script = sorted(script, key=lambda x: x[0])
        self._i = 0

    def poll(self, t_s: float) -> list[str]:
        out = []
        while self._i < len(self._script) and self._script[self._i][0] <= t_s:
            out.extend(self._script[self._i][1])
            self._i += 1
        return out

    @property
    def done(self) -> bool:
        return self._i >= len(self._script)


class QueueKeys:
    """Keys pushed from any thread (``push``) and polled by the loop."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[str] = queue.SimpleQueue()

    def push(self, ch: str) -> None:
        self._q.put(ch)

    def poll(self, t_s: float) -> list[str]:
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out


class TerminalKeys(QueueKeys):
    """Reads single keys from a terminal in cbreak mode, in a daemon thread.

    Args:
        fd: the terminal's file descriptor (default stdin). Not a terminal: no keys.
    """

    def __init__(self, fd: int | None = None) -> None:
        super().__init__()
        self.fd = sys.stdin.fileno() if fd is None else fd
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved = None

    @property
    def active(self) -> bool:
        return self._thread is not None

    def start(self) -> TerminalKeys:
        try:
            import termios
            import tty

            if not os.isatty(self.fd):
                return self
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        except (ImportError, OSError, ValueError):
            return self
        self._thread = threading.Thread(target=self._read, name="showctl-keys", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        import select

        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.1)
                if ready:
                    data = os.read(self.fd, 32)
                    if not data:
                        return
                    for ch in data.decode("utf-8", "ignore"):
                        self.push(ch)
            except (OSError, ValueError):
                return

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            import termios

            try:
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            except (OSError, termios.error):
                pass
            self._saved = None
