"""The compiler: a validated :class:`ShowSpec` → a :class:`CompiledShow`.

Every drone starts on the ground at its home and every move starts and ends at rest, so the
per-drone trajectories (quintic pieces, x, y, z, yaw) are continuous in position, velocity and
acceleration from the ground back to the ground. Each move is an analytic motion (see
:mod:`showctl.choreo.motion`) fitted by quintic Hermite pieces at knots; all drones of a move
share its knots, so a move is one vectorized fit over (drones, knots).

Timing is never stretched: a move whose peaks exceed the platform's limits is a ShowError at the
move's line, naming the shortest duration that would work (found by bisection on the duration).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from showctl.choreo.assign import assignment, total_squared_distance
from showctl.choreo.hermite import quintic_hermite
from showctl.choreo.limits import Peaks, Violation, sampled_peaks, violations, worst_drones
from showctl.choreo.profiles import RAMP_PEAK_ACCEL
from showctl.choreo.motion import Orbit, Profile, SplinePath, Still, Straight, TooManyPieces, WaveMotion
from showctl.choreo.yaw import YawMode, yaw_at_knots
from showctl.compiled import CompiledShow, SourceRef
from showctl.dsl.base import suggest
from showctl.dsl.formations import FormationSizeError, FormationSpec, formation_points
from showctl.dsl.moves import Goto, Step, YawDetail
from showctl.dsl.spec import ShowSpec
from showctl.dsl.timing import Duration, TimingError, parse_time_point
from showctl.errors import ConfigError, ShowError
from showctl.platform import PlatformProfile, load_profile
from showctl.stage import Stage
from showctl.trajectory import Trajectory, TrajectorySet

MAX_MOVE_S = 3 * 3600.0
"""Longest single move (s)."""
MIN_MOVE_S = 1e-3
"""Shortest duration of anything (s): a millisecond; shorter pieces are numerically meaningless."""
MAX_SHOW_S = 4 * 3600.0
"""Longest show (s)."""
MAX_STEPS = 20_000
"""Most steps after expanding repeats."""
MAX_DRONE_PIECES = 1_500_000
"""Most polynomial pieces summed over drones (bounds memory at about 300 MB)."""
MAX_ASSIGNMENT_WORK = 1e11
"""Most assignment work, Σ n²·M over distinct optimal assignments (the Hungarian method is
O(n²·M)); 500 drones may do 800 distinct assignments, 2,000 drones about a dozen."""
ABOVE_HOME_TOL_M = 0.01
"""How far from straight above its home a drone may be when it lands."""

Path_ = tuple[str | int, ...]


@dataclass
class _Block:
    drones: np.ndarray  # (n,) fleet indices
    breaks_s: np.ndarray  # (K+1,) absolute
    coeffs: np.ndarray  # (n, K, 6, 4)
    source: int


class _Compiler:
    def __init__(self, spec: ShowSpec, profile: PlatformProfile, stage: Stage) -> None:
        self.spec = spec
        self.smap = spec.source
        self.profile = profile
        self.stage = stage
        self.music = spec.music_model
        self.names = spec.fleet.drone_names
        self.n = len(self.names)
        self.name_index = {name: i for i, name in enumerate(self.names)}
        self.homes = self._homes()
        self.pos = self.homes.copy()
        self.yaw = np.full(self.n, math.radians(spec.fleet.heading))
        self.air = np.zeros(self.n, dtype=bool)
        self.blocks: list[_Block] = []
        self.sources: list[SourceRef] = []
        self._source_ids: dict[tuple[Path_, str], int] = {}
        self.warnings: list[str] = []
        self.steps = 0
        self.pieces = 0
        self.assign_work = 0.0
        self._assign_cache: dict[tuple[bytes, bytes, bytes], np.ndarray] = {}
        self.places: dict[tuple[str, int], np.ndarray] = {}
        """(formation name, drones flying to it) → (N,) point index each drone last took, −1."""
        self._check_spacing(self.homes, (("fleet", "home")), "homes")

    # --- helpers ----------------------------------------------------------------------
    def err(self, path: Path_, message: str, hint: str | None = None) -> ShowError:
        # Point at the key (`goto:`, `duration:`): in block style the value starts a line later.
        return self.smap.error(message, path, hint=hint, key=True)

    def where(self, path: Path_) -> str:
        line, _ = self.smap.locate(path)
        return f"line {line}" if line is not None else "show"

    def source(self, path: Path_, label: str) -> int:
        key = (path, label)
        if key not in self._source_ids:
            line, col = self.smap.locate(path, key=True)  # the move's key, e.g. `goto:`
            self._source_ids[key] = len(self.sources)
            self.sources.append(SourceRef(self.smap.file, line, col, label))
        return self._source_ids[key]

    def seconds(self, d: Duration, path: Path_, what: str = "duration") -> float:
        try:
            s = d.seconds(self.music)
        except TimingError as exc:
            raise self.err(path, str(exc), hint="add `music: {bpm: 120, beats_per_bar: 4}` or use seconds") from None
        if not s > 0:
            raise self.err(path, f"{what} must be positive, got {d}", hint="durations are > 0, e.g. `2s` or `4 beats`")
        if s < MIN_MOVE_S:
            raise self.err(path, f"{what} {d} is shorter than a millisecond", hint="durations are at least `1ms`")
        if s > MAX_MOVE_S:
            raise self.err(path, f"{what} {d} is longer than {MAX_MOVE_S / 3600:g} h")
        return s

    def fmt_duration(self, s: float) -> str:
        if self.music is None:
            return f"{s:.2f} s"
        return f"{s:.2f} s ({s / self.music.beat_s:.2f} beats)"

    def _homes(self) -> np.ndarray:
        fleet = self.spec.fleet
        path: Path_ = ("fleet", "home")
        if fleet.home is None:
            spacing = max(2.0, 1.5 * self.stage.d_safe_m)
            cols = math.ceil(math.sqrt(self.n))
            rows = math.ceil(self.n / cols)
            jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
            pts = np.stack([(jj.ravel() - (cols - 1) / 2) * spacing, (ii.ravel() - (rows - 1) / 2) * spacing,
                            np.full(rows * cols, self.stage.ground_z_m)], axis=1)[: self.n]
            return pts
        if isinstance(fleet.home, FormationSpec):
            try:
                pts = formation_points(fleet.home, self.n, self.smap.base_dir)[: self.n]
            except FormationSizeError as exc:
                raise self.err(path, f"fleet.home: {exc}", hint="give at least one home per drone") from None
        else:
            pts = np.asarray(fleet.home, dtype=float).reshape(-1, 3)
        off = np.abs(pts[:, 2] - self.stage.ground_z_m)
        if np.any(off > 1e-6):
            i = int(np.argmax(off))
            raise self.err(path, f"home of {self.names[i]} is at z = {pts[i, 2]:g} m, not on the ground "
                           f"(z = {self.stage.ground_z_m:g} m)", hint="homes are ground positions; set their z to stage.ground_z")
        return pts

    def _check_spacing(self, pts: np.ndarray, path: Path_, what: str) -> None:
        if pts.shape[0] >= 2:
            dist, idx = cKDTree(pts).query(pts, k=2)
            i = int(np.argmin(dist[:, 1]))
            d, j = float(dist[i, 1]), int(idx[i, 1])
            if d < self.stage.d_safe_m - 1e-9:
                self.warnings.append(
                    f"{self.where(path)}: {what}: {self.names[i]} and {self.names[j]} are {d:.2f} m apart, "
                    f"closer than the controller's d_safe {self.stage.d_safe_m:.2f} m "
                    f"(min_separation {self.stage.min_separation_m:g} + inflation {self.stage.inflation_m:g})"
                )
        inner = self.stage.inner_fence
        outside = inner.signed_distance(pts) < -1e-9
        if what != "homes" and np.any(outside):
            i = int(np.argmax(outside))
            self.warnings.append(
                f"{self.where(path)}: {what}: {int(outside.sum())} drone(s) outside the controller's inner fence "
                f"(e.g. {self.names[i]} at {np.round(pts[i], 2).tolist()}); the controller will hold them inside"
            )

    def resolve_group(self, ref, path: Path_, active: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
        if isinstance(ref, str):
            if ref == "all":
                members = list(range(self.n))
            elif ref in self.spec.groups:
                g = self.spec.groups[ref]
                members = list(g) if isinstance(g, list) else list(range(g.start, self.n if g.stop is None else min(g.stop, self.n), g.step))
            elif ref in self.name_index:
                members = [ref]
            else:
                guess = suggest(ref, list(self.spec.groups) + ["all"])
                raise self.err(path, f"unknown group {ref!r}",
                               hint=f"did you mean {guess!r}?" if guess else "define it under `groups:`")
        else:
            members = list(ref)
        out = []
        for m in members:
            if isinstance(m, bool):
                raise self.err(path, f"{m!r} is not a drone")
            if isinstance(m, int):
                if not 0 <= m < self.n:
                    raise self.err(path, f"drone index {m} out of range 0..{self.n - 1}")
                out.append(m)
            elif m in self.name_index:
                out.append(self.name_index[m])
            else:
                guess = suggest(str(m), self.names)
                raise self.err(path, f"unknown drone {m!r}", hint=f"did you mean {guess!r}?" if guess else "use a fleet name or index")
        idx = np.asarray(out, dtype=np.int64)
        if idx.size == 0:
            raise self.err(path, "empty group", hint="list at least one drone")
        if np.unique(idx).size != idx.size:
            raise self.err(path, "a drone is listed twice in the group")
        outside = np.setdiff1d(idx, active)
        if outside.size:
            raise self.err(path, f"drone {self.names[int(outside[0])]} is not among the drones of this part of the show",
                           hint="a group inside a parallel branch must be part of the branch's group")
        return idx

    def yaw_mode(self, spec, default_center: np.ndarray | None) -> YawMode:  # type: ignore[no-untyped-def]
        if spec is None or spec in ("keep", "fixed"):
            return YawMode("keep")
        if isinstance(spec, (int, float)):
            return YawMode("fixed", heading_rad=math.radians(float(spec)))
        if spec == "face_center":
            return YawMode("face_center", center_m=default_center)
        if spec == "face_travel":
            return YawMode("face_travel")
        assert isinstance(spec, YawDetail)
        if spec.mode == "fixed":
            return YawMode("fixed", heading_rad=None if spec.heading is None else math.radians(spec.heading))
        if spec.mode == "face_center":
            c = np.asarray(spec.center) if spec.center is not None else default_center
            return YawMode("face_center", center_m=c)
        return YawMode(spec.mode, min_speed_mps=spec.min_speed)

    # --- fitting ---------------------------------------------------------------------
    def fit(self, motion, yaw: YawMode, yaw0: np.ndarray, blend_s: float, pieces_hint: int = 1):  # type: ignore[no-untyped-def]
        """Knots, (n, K, 6, 4) coefficients, end values and peaks of a motion."""
        knots = motion.knots()
        if yaw.varies and knots.size - 1 < pieces_hint:
            knots = np.unique(np.concatenate([knots, np.linspace(0.0, motion.duration_s, pieces_hint + 1)]))
        p, v, a = motion.evaluate(knots)
        psi, dpsi, ddpsi = yaw_at_knots(motion, knots, yaw, yaw0, blend_s)
        P = np.concatenate([p, psi[..., None]], axis=-1)
        V = np.concatenate([v, dpsi[..., None]], axis=-1)
        A = np.concatenate([a, ddpsi[..., None]], axis=-1)
        # Exactly at rest at both ends, so consecutive moves join without rounding residue.
        V[:, [0, -1], :] = 0.0
        A[:, [0, -1], :] = 0.0
        coeffs = quintic_hermite(np.diff(knots), P, V, A)
        peaks = sampled_peaks(coeffs, np.diff(knots))
        if isinstance(motion, Straight):
            hs, ha, cl, de = motion.exact_peaks()
            peaks = peaks.merged(Peaks(hs, ha, cl, de, np.zeros_like(hs)))
        return knots, coeffs, P[:, -1, :], peaks

    def fly(
        self,
        make: Callable[[float, np.ndarray | None], object],
        duration_s: float,
        drones: np.ndarray,
        path: Path_,
        label: str,
        t: float,
        yaw: YawMode,
        blend: Callable[[float], float],
        pieces: Callable[[float], int] = lambda T: 1,
        timed_by: str = "duration",
    ) -> float:
        """Fit one move for ``drones`` starting at ``t``, check limits, append it, advance state."""
        n = drones.size
        motion = make(duration_s, None)
        try:
            knots_est = motion.knots().size - 1  # type: ignore[attr-defined]
        except TooManyPieces as exc:
            raise self.err(path, f"{label}: {exc}", hint="shorten the move or lengthen its period") from None
        if self.pieces + n * max(knots_est, pieces(duration_s)) > MAX_DRONE_PIECES:
            raise self.err(path, f"{label}: the show needs more than {MAX_DRONE_PIECES} trajectory pieces",
                           hint="shorten long curved moves or use fewer drones")
        knots, coeffs, end, peaks = self.fit(motion, yaw, self.yaw[drones], blend(duration_s), pieces(duration_s))
        bad = violations(peaks, self.profile)
        if bad:
            raise self._infeasible(bad[0], make, duration_s, drones, path, label, yaw, blend, pieces, peaks, timed_by)
        src = self.source(path, label)
        self.blocks.append(_Block(drones, t + knots, coeffs, src))
        self.pieces += n * (knots.size - 1)
        self.pos[drones] = end[:, :3]
        self.yaw[drones] = end[:, 3]
        return t + float(knots[-1])

    def _infeasible(self, v: Violation, make, T, drones, path, label, yaw, blend, pieces, peaks, timed_by) -> ShowError:  # type: ignore[no-untyped-def]
        who = self.names[int(drones[v.drone])]
        limit_text = (f"{label}: {v.what} {v.value:.3g} {v.unit} exceeds the {self.profile.name} limit "
                      f"{v.limit:.3g} {v.unit} ({v.field}) for drone {who} in {self.fmt_duration(T)}")
        if timed_by == "speed":
            return self.err(path, limit_text, hint=f"lower `speed` or `accel` (or override {v.field} under fleet.overrides)")
        sel = worst_drones(peaks, self.profile)

        def ok(T_try: float) -> bool:
            m = make(T_try, sel)
            _, _, _, pk = self.fit(m, yaw, self.yaw[drones[sel]], blend(T_try), pieces(T_try))
            return not violations(pk, self.profile)

        lo, hi = T, T * 1.25
        while True:
            try:
                if ok(hi):
                    break
            except TooManyPieces:
                hi = math.inf
            lo, hi = hi, hi * 2
            if hi > MAX_MOVE_S:
                why = ("a drone passes close to the point it faces, or the heading must turn too fast"
                       if v.field == "max_yaw_rate_radps" else "reduce its amplitude relative to its period")
                return self.err(path, limit_text, hint=f"no duration makes this move flyable: {why}")
        for _ in range(40):
            if hi - lo < 1e-3:
                break
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        shortest = math.ceil(hi * 100) / 100
        fix = "turn less" if v.field == "max_yaw_rate_radps" else "shorten its distance"
        return self.err(path, limit_text, hint=f"the shortest duration that works is {self.fmt_duration(shortest)}; "
                        f"lengthen the move (timing is never stretched automatically) or {fix}")

    def assign(self, start: np.ndarray, pts: np.ndarray, prefer: np.ndarray | None, path: Path_) -> np.ndarray:
        """Optimal assignment, cached (repeats revisit the same positions) and budgeted."""
        key = (start.tobytes(), pts.tobytes(), b"" if prefer is None else prefer.tobytes())
        if key not in self._assign_cache:
            self.assign_work += float(start.shape[0]) ** 2 * pts.shape[0]
            if self.assign_work > MAX_ASSIGNMENT_WORK:
                raise self.err(path, "the show needs too many large formation assignments",
                               hint="use `keep_order: true` for some moves, or fewer drones")
            self._assign_cache[key] = assignment(start, pts, prefer)
        return self._assign_cache[key]

    def hold(self, drones: np.ndarray, t: float, duration_s: float, path: Path_, label: str) -> float:
        if drones.size == 0 or duration_s <= 0:
            return t + max(duration_s, 0.0)
        coeffs = np.zeros((drones.size, 1, 6, 4))
        coeffs[:, 0, 0, :3] = self.pos[drones]
        coeffs[:, 0, 0, 3] = self.yaw[drones]
        self.blocks.append(_Block(drones, np.array([t, t + duration_s]), coeffs, self.source(path, label)))
        self.pieces += drones.size
        return t + duration_s

    # --- sequence ---------------------------------------------------------------------
    def run(self, steps: list[Step], base: Path_, active: np.ndarray, t: float) -> float:
        for i, step in enumerate(steps):
            t = self.step(step, base + (i,), active, t)
        return t

    def step(self, step: Step, path: Path_, active: np.ndarray, t: float) -> float:
        self.steps += 1
        if self.steps > MAX_STEPS:
            raise self.err(path, f"more than {MAX_STEPS} steps after expanding repeats", hint="use fewer repeats")
        if step.at is not None:
            at = step.at
            value = self.spec.cues.get(at, at) if isinstance(at, str) else at
            try:
                t_at = parse_time_point(value, self.music)
            except TimingError as exc:
                guess = suggest(str(at), list(self.spec.cues)) if isinstance(at, str) else None
                raise self.err(path + ("at",), str(exc), hint=f"did you mean cue {guess!r}?" if guess else
                               "write `bar 17`, `17:3`, `32s` or a name from `cues:`") from None
            if t_at < t - 1e-9:
                raise self.err(path + ("at",), f"this step should start at {t_at:.3f} s but the steps before it end at {t:.3f} s",
                               hint="shorten the steps before it or move the `at:` later; timing is never stretched")
            if t_at > t + 1e-9:
                t = self.hold(active, t, t_at - t, path + ("at",), "hold until cue")
        kind = step.kind
        mpath = path + (kind,)
        if kind == "parallel":
            t = self._parallel(step.parallel, mpath, active, t)  # type: ignore[arg-type]
        elif kind == "repeat":
            rep = step.repeat
            for _ in range(rep.times):  # type: ignore[union-attr]
                t = self.run(rep.do, mpath + ("do",), active, t)  # type: ignore[union-attr]
        else:
            move = step.move
            drones = active if move.group is None else self.resolve_group(move.group, mpath + ("group",), active)
            t0 = t
            t = getattr(self, f"_{'orbit' if kind == 'rotate' else kind}")(move, mpath, drones, t)
            rest = np.setdiff1d(active, drones)
            self.hold(rest, t0, t - t0, mpath, f"{kind} (others hold)")
        if t > MAX_SHOW_S:
            raise self.err(path, f"the show is longer than {MAX_SHOW_S / 3600:g} h")
        return t

    def _parallel(self, branches, path: Path_, active: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        groups = [self.resolve_group(b.group, path + (i, "group"), active) for i, b in enumerate(branches)]
        allm = np.concatenate(groups)
        if np.unique(allm).size != allm.size:
            raise self.err(path, "a drone is in more than one branch of this parallel step",
                           hint="branches must use disjoint groups")
        ends = [self.run(b.do, path + (i, "do"), g, t) for i, (b, g) in enumerate(zip(branches, groups))]
        t_end = max(ends)
        for i, (g, e) in enumerate(zip(groups, ends)):
            if e < t_end - 1e-12:
                self.hold(g, e, t_end - e, path + (i,), "hold (branch ended early)")
        self.hold(np.setdiff1d(active, allm), t, t_end - t, path, "parallel (others hold)")
        return t_end

    def _require_air(self, drones: np.ndarray, path: Path_, kind: str) -> None:
        ground = drones[~self.air[drones]]
        if ground.size:
            raise self.err(path, f"{kind}: drone {self.names[int(ground[0])]} is on the ground",
                           hint="add a `takeoff` before this move")

    # --- moves ------------------------------------------------------------------------
    def _takeoff(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        up = drones[self.air[drones]]
        if up.size:
            raise self.err(path, f"takeoff: drone {self.names[int(up[0])]} is already flying")
        T = self.seconds(m.duration, path + ("duration",))
        start = self.pos[drones].copy()
        end = start.copy()
        end[:, 2] = self.stage.ground_z_m + m.height

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            return Straight(start[s], end[s], Profile(T_))

        yaw = self.yaw_mode(m.yaw, end.mean(axis=0))
        t = self.fly(make, T, drones, path, "takeoff", t, yaw, lambda T_: T_, lambda T_: self._yaw_pieces(yaw, T_))
        self.air[drones] = True
        return t

    def _land(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        self._require_air(drones, path, "land")
        off = np.hypot(*(self.pos[drones, :2] - self.homes[drones, :2]).T)
        if np.any(off > ABOVE_HOME_TOL_M):
            i = int(drones[np.argmax(off)])
            raise self.err(path, f"land: drone {self.names[i]} is {off.max():.2f} m from straight above its home",
                           hint="fly back first: `- goto: {formation: home, duration: ...}`")
        T = self.seconds(m.duration, path + ("duration",))
        start = self.pos[drones].copy()
        end = self.homes[drones].copy()

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            return Straight(start[s], end[s], Profile(T_))

        yaw = self.yaw_mode(m.yaw, end.mean(axis=0))
        t = self.fly(make, T, drones, path, "land", t, yaw, lambda T_: T_, lambda T_: self._yaw_pieces(yaw, T_))
        self.pos[drones] = end  # exactly on the home
        self.air[drones] = False
        return t

    def _hold(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        T = self.seconds(m.duration, path + ("duration",))
        yaw = self.yaw_mode(m.yaw, self.pos[drones].mean(axis=0))
        if yaw.mode == "keep":
            return self.hold(drones, t, T, path, "hold")
        if yaw.varies or yaw.mode == "fixed":
            self._require_air(drones, path, "hold with a heading")
        start = self.pos[drones].copy()

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            return Still(start if sel is None else start[sel], T_)

        return self.fly(make, T, drones, path, "hold", t, yaw, lambda T_: T_)

    @staticmethod
    def _yaw_pieces(yaw: YawMode, T: float) -> int:
        return max(4, math.ceil(T / 0.5)) if yaw.varies else 1

    def _formation_targets(self, m: Goto, path: Path_, drones: np.ndarray) -> tuple[np.ndarray, bool, str | None]:
        n = drones.size
        ref = m.formation
        if isinstance(ref, str) and ref == "home":
            pts = self.homes[drones].copy()
            pts[:, 2] = self.pos[drones, 2] if m.height is None else self.stage.ground_z_m + m.height
            keep = True if m.keep_order is None else m.keep_order
            name = "home"
        else:
            if m.height is not None:
                raise self.err(path + ("height",), "`height` applies to `formation: home` only",
                               hint="set the height in the formation (its center or points)")
            if isinstance(ref, str):
                if ref not in self.spec.formations:
                    guess = suggest(ref, list(self.spec.formations) + ["home"])
                    raise self.err(path + ("formation",), f"unknown formation {ref!r}",
                                   hint=f"did you mean {guess!r}?" if guess else "define it under `formations:`")
                spec, name = self.spec.formations[ref], ref
            else:
                spec, name = ref, None
            try:
                pts = formation_points(spec, n, self.smap.base_dir)
            except FormationSizeError as exc:
                raise self.err(path + ("formation",), f"goto {name or spec.shape}: {exc}",
                               hint="give the formation at least as many points as drones fly to it") from None
            keep = bool(m.keep_order)
        return pts + np.asarray(m.offset), keep, name

    def _goto(self, m: Goto, path: Path_, drones: np.ndarray, t: float) -> float:
        self._require_air(drones, path, "goto")
        pts, keep, name = self._formation_targets(m, path, drones)
        start = self.pos[drones].copy()
        label = f"goto {name or 'formation'}"
        if keep:
            end = pts[: drones.size].copy()
            opt = self.assign(start, pts, None, path)
            worse = total_squared_distance(start, end) - total_squared_distance(start, pts[opt])
            if worse > 1e-6 * max(total_squared_distance(start, pts[opt]), 1.0):
                self.warnings.append(
                    f"{self.where(path)}: {label}: keeping the order is {worse:.1f} m² (total squared distance) "
                    "longer than the optimal assignment, so paths may cross; validate checks the clearance"
                )
        else:
            key = (name, drones.size) if name is not None else None
            memory = self.places.get(key) if key else None
            cols = self.assign(start, pts, None if memory is None else memory[drones], path)
            end = pts[cols]
            if key is not None:
                self.places.setdefault(key, np.full(self.n, -1, dtype=np.int64))[drones] = cols
        dist = np.linalg.norm(end - start, axis=1)
        if m.speed is not None:
            d_max = float(dist.max())
            if d_max < 1e-3:
                raise self.err(path, f"{label}: the drones are already there; a speed-timed move needs a distance",
                               hint="use `hold` instead")
            acc = m.accel if m.accel is not None else self.profile.max_horizontal_accel_mps2
            ramp = RAMP_PEAK_ACCEL * m.speed / acc  # peak φ̈ = 1.5·r/T_r at cruise rate r
            if d_max / m.speed >= ramp:
                T = d_max / m.speed + ramp
            else:  # too short to reach the speed: ramp up and straight down (peak 6·D/T²)
                T = math.sqrt(6.0 * d_max / acc)
                ramp = T / 2
            prof_kind, timed_by = "ramp", "speed"
        else:
            T = self.seconds(m.duration, path + ("duration",))  # type: ignore[arg-type]
            ramp, prof_kind, timed_by = 0.0, "min_jerk", "duration"
        centre = end.mean(axis=0)
        yaw = self.yaw_mode(m.yaw, centre)

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            return Straight(start[s], end[s], Profile(T_, prof_kind, ramp), pieces=self._yaw_pieces(yaw, T_))

        t = self.fly(make, T, drones, path, label, t, yaw, lambda T_: T_, lambda T_: self._yaw_pieces(yaw, T_), timed_by)
        self.pos[drones] = end
        self._check_spacing(self.pos, path, label)
        return t

    def _ramp(self, d: Duration | None, path: Path_, T: float, default: float) -> float:
        if d is None:
            return min(default, T / 2)
        return min(self.seconds(d, path, "ramp"), T / 2)

    def _orbit(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        self._require_air(drones, path, "orbit")
        T = self.seconds(m.duration, path + ("duration",))
        start = self.pos[drones].copy()
        if m.center is not None:
            center = np.asarray(m.center, dtype=float)
        elif m.formation is not None:
            if m.formation not in self.spec.formations and m.formation != "home":
                guess = suggest(m.formation, list(self.spec.formations))
                raise self.err(path + ("formation",), f"unknown formation {m.formation!r}",
                               hint=f"did you mean {guess!r}?" if guess else "define it under `formations:`")
            if m.formation == "home":
                center = self.homes[drones].mean(axis=0)
            else:
                try:
                    center = formation_points(self.spec.formations[m.formation], drones.size, self.smap.base_dir)[: drones.size].mean(axis=0)
                except FormationSizeError as exc:
                    raise self.err(path + ("formation",), str(exc)) from None
        else:
            center = start.mean(axis=0)
        axis = np.asarray(m.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise self.err(path + ("axis",), "orbit axis must not be zero", hint="e.g. `axis: [0, 0, 1]`")
        axis = axis / norm
        angle = 2 * math.pi * m.turns
        ramp_d = m.ramp
        yaw = self.yaw_mode(m.yaw, center)

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            ramp = self._ramp(ramp_d, path + ("ramp",), T_, T_ / 4)
            return Orbit(start[s], center, axis, angle, Profile(T_, "ramp", ramp))

        label = f"orbit {m.formation}" if m.formation else "orbit"
        t = self.fly(make, T, drones, path, label, t, yaw, lambda T_: self._ramp(ramp_d, path, T_, T_ / 4))
        self._check_spacing(self.pos, path, label)
        return t

    def _wave(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        self._require_air(drones, path, "wave")
        T = self.seconds(m.duration, path + ("duration",))
        period = self.seconds(m.period, path + ("period",), "period")
        direction = np.asarray(m.direction, dtype=float)
        norm = float(np.linalg.norm(direction))
        if norm < 1e-9:
            raise self.err(path + ("direction",), "wave direction must not be zero", hint="e.g. `direction: [0, 0, 1]`")
        direction = direction / norm
        start = self.pos[drones].copy()
        n = drones.size
        if m.phase_by == "index":
            key = np.arange(n, dtype=float)
        elif m.phase_by in ("x", "y"):
            key = start[:, 0 if m.phase_by == "x" else 1]
        else:
            c = start.mean(axis=0)
            key = np.mod(np.arctan2(start[:, 1] - c[1], start[:, 0] - c[0]), 2 * math.pi)
        rank = np.empty(n)
        rank[np.argsort(key, kind="stable")] = np.arange(n)
        step_rad = math.radians(m.phase_step) if m.phase_step is not None else 2 * math.pi / n
        phases = rank * step_rad
        ramp_d = m.ramp
        yaw = self.yaw_mode(m.yaw, start.mean(axis=0))

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            ramp = self._ramp(ramp_d, path + ("ramp",), T_, min(period, T_ / 4))
            return WaveMotion(start[s], direction, m.amplitude, period, phases[s], T_, ramp)

        return self.fly(make, T, drones, path, "wave", t, yaw,
                        lambda T_: self._ramp(ramp_d, path, T_, min(period, T_ / 4)))

    def _path(self, m, path: Path_, drones: np.ndarray, t: float) -> float:  # type: ignore[no-untyped-def]
        self._require_air(drones, path, "path")
        T = self.seconds(m.duration, path + ("duration",))
        start = self.pos[drones].copy()
        if isinstance(m.waypoints, list):
            if not m.waypoints:
                raise self.err(path + ("waypoints",), "path needs at least one waypoint")
            wp = np.broadcast_to(np.asarray(m.waypoints, dtype=float)[None], (drones.size, len(m.waypoints), 3)).copy()
        else:
            lists = []
            for d in drones:
                name = self.names[int(d)]
                if name not in m.waypoints:
                    raise self.err(path + ("waypoints",), f"path: no waypoints for drone {name}",
                                   hint="give every drone of the move its list, or one list for all")
                lists.append(m.waypoints[name])
            extra = set(m.waypoints) - {self.names[int(d)] for d in drones}
            if extra:
                raise self.err(path + ("waypoints",), f"path: drone {sorted(extra)[0]!r} does not take part in this move")
            lengths = {len(x) for x in lists}
            if len(lengths) != 1 or 0 in lengths:
                raise self.err(path + ("waypoints",), "path: every drone needs the same (non-zero) number of waypoints",
                               hint="all drones follow the waypoints on one common schedule")
            wp = np.asarray(lists, dtype=float)
        if m.relative:
            wp = wp + start[:, None, :]
        pts = np.concatenate([start[:, None, :], wp], axis=1)
        ramp_d = m.ramp
        yaw = self.yaw_mode(m.yaw, start.mean(axis=0))

        def make(T_: float, sel):  # type: ignore[no-untyped-def]
            s = slice(None) if sel is None else sel
            ramp = self._ramp(ramp_d, path + ("ramp",), T_, T_ / 4)
            return SplinePath(pts[s], Profile(T_, "ramp", ramp))

        t = self.fly(make, T, drones, path, "path", t, yaw, lambda T_: self._ramp(ramp_d, path, T_, T_ / 4))
        self._check_spacing(self.pos, path, "path end")
        return t

    # --- result ----------------------------------------------------------------------
    def trajectories(self) -> list[Trajectory]:
        per: list[list[tuple[np.ndarray, np.ndarray, int]]] = [[] for _ in range(self.n)]
        for b in self.blocks:
            for j, d in enumerate(b.drones):
                per[int(d)].append((b.breaks_s, b.coeffs[j], b.source))
        out = []
        for i, parts in enumerate(per):
            parts.sort(key=lambda p: p[0][0])
            breaks = np.concatenate([parts[0][0]] + [p[0][1:] for p in parts[1:]])
            coeffs = np.concatenate([p[1] for p in parts])
            sources = np.concatenate([np.full(p[1].shape[0], p[2]) for p in parts])
            for a, b in zip(parts, parts[1:]):
                assert abs(a[0][-1] - b[0][0]) < 1e-9, f"gap in drone {i}"
            out.append(Trajectory(breaks, coeffs, sources))
        return out


def _profile(spec: ShowSpec, name: str | None, overrides: dict | None) -> PlatformProfile:
    fleet = spec.fleet
    platform = name or fleet.platform
    if platform.endswith((".yaml", ".yml")) and not Path(platform).is_absolute():
        candidate = spec.source.base_dir / platform
        if candidate.exists():
            platform = str(candidate)
    try:
        return load_profile(platform, {**fleet.overrides, **(overrides or {})})
    except ConfigError as exc:
        if name is not None or overrides:
            raise  # the bad value came from the caller (command line), not from the file
        path = ("fleet", "overrides") if "override" in exc.message else ("fleet", "platform")
        raise spec.source.error(exc.message, path, hint=exc.hint) from None


def compile_spec(spec: ShowSpec, profile: str | None = None, overrides: dict | None = None) -> CompiledShow:
    """Compile a validated spec.

    Args:
        spec: the show.
        profile: a platform profile name or path replacing ``fleet.platform``.
        overrides: profile fields replacing those of ``fleet.overrides``.
    Raises:
        ShowError: an impossible move (with the shortest duration that works), bad references,
            drones flying before take-off or not landed at the end.
    """
    prof = _profile(spec, profile, overrides)
    stage = spec.stage.to_stage()
    comp = _Compiler(spec, prof, stage)
    t0 = spec.start_s()
    active = np.arange(comp.n)
    t_end = comp.run(spec.sequence, ("sequence",), active, t0)
    if t_end <= t0:
        raise spec.source.error("the sequence takes no time", ("sequence",))
    flying = np.flatnonzero(comp.air)
    if flying.size:
        raise spec.source.error(
            f"the show ends with {flying.size} drone(s) in the air (e.g. {comp.names[int(flying[0])]})",
            ("sequence", len(spec.sequence) - 1), hint="end the sequence with `- land: {duration: ...}`",
        )
    trajs = comp.trajectories()
    return CompiledShow(
        name=spec.show,
        drone_names=comp.names,
        trajectories=TrajectorySet(trajs),
        homes_m=comp.homes,
        stage=stage,
        profile=prof,
        music=spec.music_model,
        sources=tuple(comp.sources),
        origin="compiled",
        warnings=tuple(comp.warnings),
        metadata={"source_file": spec.source.file, "description": spec.description},
    )
