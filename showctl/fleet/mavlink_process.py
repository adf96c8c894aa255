"""A MAVLink fleet whose links live in their own process (``io: process`` in FLEET.yaml, the default).

Why: 50 vehicles send about 3,000 messages a second; pymavlink parses them in Python (about 90 µs
each with showctl's bookkeeping, a third of a core), and in the control loop's process that
parsing holds the interpreter lock the 40 Hz tick needs: the tick's p99 was 17× the simulator's
(``showctl bench fly --fleet``, docs/experiments.md). Here a child process owns every link — the
sockets, the parser, the trackers, MAVLink signing, the heartbeats and the life-cycle commands
(it runs an ordinary :class:`~showctl.fleet.mavlink.MavlinkFleet`) — and the control process
talks to it over one pipe:

- the child publishes the vehicles' state every ``PUBLISH_PERIOD_S`` (stamps in the machine's
  monotonic clock, with the vehicles' status arrays, the released and taking-off flags and their
  events), and ``read_state`` returns the latest snapshot with its stamps in the caller's clock:
  the tick never waits for the child (a synchronous round trip per tick waited for the child's
  turn on a loaded machine: tick p50 146 ms at 50 drones, worse than one process);
- ``send`` is one message, not waited for (an error in the child is raised by the next call);
- every other method (connect, preflight, modes, arming, landing, waiting for the disarm) is a
  call that the child runs on a thread of its own, so a long one (arming at T − 2 s) never holds
  up the ticks, as in one process.

The child ignores SIGINT and SIGTERM (the operator's Ctrl-C lands the drones through the control
process, which needs the links alive for it) and closes its links and exits when the pipe closes:
when the control process exits, or dies (the vehicles then lose showctl's heartbeat and their own
GCS failsafe acts). If the child dies, every vehicle reads as without link (the LPs hover and the
runner reports the links lost), and calls raise FleetError.
"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import Future
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from showctl.errors import FleetError, ShowctlError
from showctl.fleet.base import Fleet, FleetState

PUBLISH_PERIOD_S = 0.01
"""The child's state snapshots: 100 Hz, so a tick's state is at most 10 ms behind what arrived
(its stamps are the measurements' own, so the LP's freshness rule sees the true age)."""

SNAPSHOT_ID = -2
"""The id of a state snapshot on the pipe (replies carry their request's id, ≥ 0)."""

CHILD_SWITCH_INTERVAL_S = 0.001
"""The child's interpreter switch interval: its receive thread parses in long bursts, and a
request waiting for the lock would otherwise wait up to Python's default 5 ms."""


def _encode_error(exc: BaseException) -> tuple[str, str, str, str | None]:
    hint = getattr(exc, "hint", None)
    message = getattr(exc, "message", None) or str(exc)
    return (type(exc).__module__, type(exc).__qualname__, str(message), hint if isinstance(hint, str) else None)


def _decode_error(module: str, name: str, message: str, hint: str | None) -> Exception:
    import importlib

    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        cls = None
    if isinstance(cls, type) and issubclass(cls, ShowctlError):
        try:
            return cls(message, hint)
        except TypeError:
            pass
    if isinstance(cls, type) and issubclass(cls, (ValueError, TypeError, LookupError)):
        try:
            return cls(message)
        except TypeError:
            pass
    return FleetError(f"the MAVLink I/O process failed: {name}: {message}", hint=hint)


def _serve(fleet_file: str, conn) -> None:
    """The child: one MavlinkFleet, requests from the pipe, replies (id, ok, payload)."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.setswitchinterval(CHILD_SWITCH_INTERVAL_S)
    from showctl.fleet.mavlink import MavlinkFleet

    send_lock = threading.Lock()
    send_error: list[BaseException] = []

    def reply(rid: int, ok: bool, payload: Any) -> None:
        with send_lock:
            try:
                conn.send((rid, ok, payload))
            except (OSError, ValueError, BrokenPipeError):
                pass

    try:
        fleet = MavlinkFleet.from_file(fleet_file, clock=time.monotonic)  # stamps on the machine's clock
    except BaseException as exc:  # noqa: BLE001 - told to the parent, which raises it
        reply(0, False, _encode_error(exc))
        return
    methods = sorted(n for n in dir(fleet) if not n.startswith("_") and callable(getattr(fleet, n, None)))
    attrs = {"drone_names": fleet.drone_names, "command_mode": fleet.command_mode, "origin": fleet.origin,
             "_profiles": fleet._profiles, "velocity_reference": getattr(fleet, "velocity_reference", None),
             "methods": methods}
    reply(0, True, attrs)

    def run(rid: int, op: str, args: tuple, kwargs: dict) -> None:
        try:
            reply(rid, True, getattr(fleet, op)(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001
            reply(rid, False, _encode_error(exc))

    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(PUBLISH_PERIOD_S):
            try:
                now = time.monotonic()
                snap = (now, fleet.read_state(now), fleet.vehicle_status_arrays(), fleet.released(),
                        fleet.taking_off(), fleet.poll_events(),
                        _encode_error(send_error.pop(0)) if send_error else None)
            except BaseException as exc:  # noqa: BLE001 - a closed fleet at the end
                if stop.is_set():
                    return
                snap = (time.monotonic(), None, None, None, None, [], _encode_error(exc))
            reply(SNAPSHOT_ID, True, snap)

    publisher = threading.Thread(target=publish, daemon=True, name="mavlink-io-publish")
    publisher.start()
    try:
        while True:
            try:
                rid, op, args, kwargs = conn.recv()
            except (EOFError, OSError):
                break
            if op == "close":
                break
            if op == "send":
                try:
                    fleet.send(*args, **kwargs)
                except BaseException as exc:  # noqa: BLE001 - raised by the parent's next call
                    send_error.append(exc)
                continue
            if op not in methods:
                reply(rid, False, _encode_error(AttributeError(f"MavlinkFleet has no method {op}")))
                continue
            threading.Thread(target=run, args=(rid, op, args, kwargs), daemon=True, name=f"mavlink-io-{op}").start()
    finally:
        stop.set()
        publisher.join(1.0)
        fleet.close()
        with send_lock:
            try:
                conn.send((-1, True, "closed"))
            except (OSError, ValueError, BrokenPipeError):
                pass
        conn.close()


def main(argv: list[str]) -> None:
    """The child's entry: ``FD FLEET.yaml`` (FD: its end of the socket pair)."""
    _serve(argv[1], Connection(int(argv[0])))


class MavlinkFleetProcess(Fleet):
    """A :class:`~showctl.fleet.mavlink.MavlinkFleet` in a child process, behind the same interface.

    Args:
        fleet_file: the FLEET.yaml (read by the child; relative paths from its folder).
        start_timeout_s: how long the child may take to start and open its links.

    Raises:
        FleetError, ConfigError: as MavlinkFleet.from_file would (raised here from the child).
    """

    def __init__(self, fleet_file: str | Path, start_timeout_s: float = 60.0) -> None:
        # a fresh interpreter on one end of a socket pair: never a fork of a process with threads,
        # and not multiprocessing's spawn, which re-imports the caller's main script in the child
        # (a script without a __main__ guard would run again there)
        ours, theirs = socket.socketpair()
        self._pipe = Connection(ours.detach())
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", "import sys; from showctl.fleet.mavlink_process import main; main(sys.argv[1:])",
                 str(theirs.fileno()), str(Path(fleet_file).resolve())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, cwd=os.getcwd())
        finally:
            theirs.close()
        self._ids = itertools.count(1)
        self._pending: dict[int, Future] = {}
        self._pending_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._closed = False
        self._dead: str | None = None
        self._snap: tuple | None = None  # (mono_s, state, status arrays, released, taking_off)
        self._snap_lock = threading.Lock()
        self._events: list[tuple[int, str]] = []
        self._errors: list[tuple] = []
        self._offset_s: float | None = None  # caller's clock − monotonic, held within 5 ms
        hello: Future = Future()
        self._pending[0] = hello
        self._rx = threading.Thread(target=self._receive, daemon=True, name="mavlink-io-rx")
        self._rx.start()
        try:
            attrs = self._result(hello, start_timeout_s, "start")
        except BaseException:
            self._stop_child()
            raise
        self.drone_names = tuple(attrs["drone_names"])
        self.command_mode = attrs["command_mode"]
        self.origin = attrs["origin"]
        self._profiles = attrs["_profiles"]
        if attrs.get("velocity_reference") is not None:
            self.velocity_reference = attrs["velocity_reference"]
        self._methods = frozenset(attrs["methods"])
        self.pid = self._proc.pid
        """The child's process id (tests stop it by pid)."""

    # --- the pipe ----------------------------------------------------------------------------
    def _receive(self) -> None:
        while True:
            try:
                rid, ok, payload = self._pipe.recv()
            except (EOFError, OSError):
                break
            if rid == -1:
                break
            if rid == SNAPSHOT_ID:
                self._take_snapshot(payload)
                continue
            with self._pending_lock:
                fut = self._pending.pop(rid, None)
            if fut is not None:
                if ok:
                    fut.set_result(payload)
                else:
                    fut.set_exception(_decode_error(*payload))
        self._dead = self._dead or ("closed" if self._closed else "the MAVLink I/O process exited")
        with self._pending_lock:
            pending, self._pending = self._pending, {}
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(FleetError(f"{self._dead} before answering", hint="see its output above"))

    def _post(self, op: str, args: tuple = (), kwargs: dict | None = None, want: bool = True) -> Future | None:
        if self._dead is not None:
            raise FleetError(f"the MAVLink fleet is {self._dead}" if self._dead == "closed" else self._dead,
                             hint="the vehicles' own GCS failsafe acts on the lost heartbeat")
        rid = next(self._ids)
        fut: Future | None = None
        if want:
            fut = Future()
            with self._pending_lock:
                self._pending[rid] = fut
        try:
            with self._send_lock:
                self._pipe.send((rid, op, args, kwargs or {}))
        except (OSError, ValueError, BrokenPipeError) as exc:
            with self._pending_lock:
                self._pending.pop(rid, None)
            raise FleetError(f"the MAVLink I/O process is gone ({exc})") from None
        return fut

    def _result(self, fut: Future, timeout_s: float | None, what: str) -> Any:
        try:
            return fut.result(timeout=timeout_s)
        except TimeoutError:
            raise FleetError(f"the MAVLink I/O process did not answer {what} within {timeout_s:.0f} s") from None

    def _call(self, op: str, *args: Any, **kwargs: Any) -> Any:
        fut = self._post(op, args, kwargs)
        assert fut is not None
        return self._result(fut, None, op)

    def __getattr__(self, name: str) -> Any:
        # the child fleet's other methods (connect, preflight_checks, arm_for_show, land, ...) as
        # calls; only those it has, so capability probing (getattr) sees what MavlinkFleet offers
        methods = self.__dict__.get("_methods", frozenset())
        if name.startswith("_") or name not in methods:
            raise AttributeError(name)

        def call(*args: Any, **kwargs: Any) -> Any:
            return self._call(name, *args, **kwargs)

        call.__name__ = name
        return call

    # --- the tick ----------------------------------------------------------------------------
    def _take_snapshot(self, snap: tuple) -> None:
        """The receiver thread: keep the child's latest state (events and errors accumulate)."""
        mono_s, state, status, released, taking_off, events, err = snap
        with self._snap_lock:
            if state is not None:
                self._snap = (mono_s, state, status, released, taking_off)
            self._events.extend(events)
            if err is not None:
                self._errors.append(err)

    def read_state(self, t_s: float) -> FleetState:
        """The latest snapshot of the vehicles, stamps in the caller's clock ``t_s`` (never in
        its future); every vehicle without link when the I/O process is gone (never raises)."""
        with self._snap_lock:
            snap = self._snap
            err = self._errors.pop(0) if self._errors else None
        if err is not None:
            raise _decode_error(*err)
        if self._dead is not None or snap is None:
            return self._no_link(t_s)
        state = snap[1]
        # the caller's clock minus the machine's, held while it stays within 5 ms (a frozen
        # stamp stays frozen; both run at the same rate)
        offset = float(t_s) - time.monotonic()
        if self._offset_s is None or abs(offset - self._offset_s) > 0.005:
            self._offset_s = offset
        shift = self._offset_s
        return FleetState(t_s=float(t_s), pose=state.pose,
                          pose_stamp_s=np.minimum(state.pose_stamp_s + shift, t_s), velocity=state.velocity,
                          velocity_stamp_s=np.minimum(state.velocity_stamp_s + shift, t_s),
                          true_pose=state.true_pose, true_velocity=state.true_velocity, link_ok=state.link_ok,
                          battery_frac=state.battery_frac, on_ground=state.on_ground)

    def _no_link(self, t_s: float) -> FleetState:
        n = self.n_drones
        nan4 = np.full((n, 4), np.nan)
        return FleetState(t_s=float(t_s), pose=nan4, pose_stamp_s=np.full(n, -np.inf), velocity=nan4.copy(),
                          velocity_stamp_s=np.full(n, -np.inf), true_pose=nan4.copy(), true_velocity=nan4.copy(),
                          link_ok=np.zeros(n, dtype=bool), battery_frac=np.full(n, np.nan),
                          on_ground=np.zeros(n, dtype=bool))

    def send(self, t_s: float, commands: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Send (N, 4) show-frame commands (MavlinkFleet.send's rules), not waiting for the child."""
        cmd, m = self.check_commands(commands, mask)
        if self._dead is not None and not self._closed:
            return  # the links are gone with the I/O process: read_state says so, the tick goes on
        # the child's fleet runs on the machine's monotonic clock
        self._post("send", (time.monotonic(), cmd, m), want=False)

    def _latest(self, k: int, op: str) -> Any:
        snap = self._snap
        if snap is not None and self._dead is None:
            return snap[k]
        return self._call(op)

    def vehicle_status_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._latest(2, "vehicle_status_arrays")

    def released(self) -> np.ndarray:
        return self._latest(3, "released")

    def taking_off(self) -> np.ndarray:
        return self._latest(4, "taking_off")

    def poll_events(self) -> list[tuple[int, str]]:
        """What happened on the vehicles since the last call (from the child's snapshots)."""
        with self._snap_lock:
            out, self._events = self._events, []
        return out

    # --- life ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Close the child's links (it disarms nothing: the caller's landing has done that) and
        wait for it to exit."""
        if self._closed:
            return
        self._closed = True
        if self._dead is None:
            try:
                with self._send_lock:
                    self._pipe.send((0, "close", (), {}))
            except (OSError, ValueError, BrokenPipeError):
                pass
        self._stop_child()

    def _stop_child(self, timeout_s: float = 10.0) -> None:
        for stop in (None, self._proc.terminate, self._proc.kill):  # by its own pid, never by name
            if stop is not None:
                stop()
            try:
                self._proc.wait(timeout_s if stop is None else 5.0)
                break
            except subprocess.TimeoutExpired:
                continue
        self._dead = self._dead or "closed"
        try:
            self._pipe.close()
        except OSError:
            pass


def open_mavlink_fleet(fleet_file: str | Path, clock=None) -> Fleet:
    """The fleet FLEET.yaml describes, with its links in the I/O it names (``io: process``, the
    default, or ``thread``: in the caller's process, on the caller's ``clock``)."""
    from showctl.fleet.fleet_file import load_fleet_file
    from showctl.fleet.mavlink import MavlinkFleet

    spec = load_fleet_file(fleet_file)
    if spec.io == "thread":
        return MavlinkFleet.from_file(fleet_file, clock=clock)
    return MavlinkFleetProcess(fleet_file)


__all__ = ["MavlinkFleetProcess", "open_mavlink_fleet"]
