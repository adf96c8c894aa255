"""Foxglove display messages built from a tick: pure functions from arrays to JSON-ready dicts.

Frames: everything is in ``world`` (ENU, metres); each drone also gets a child frame
``drone/<name>``. Foxglove quaternions are (x, y, z, w); showctl's yaw ψ is a rotation
counter-clockwise about +z, so q = (0, 0, sin ψ/2, cos ψ/2).

Display numbers are rounded (0.1 mm positions, 1e-6 quaternions): they are for viewing; the
exact values are in the tick messages.

Each drone is one SceneEntity (id ``drone/<name>``) holding a sphere of diameter
``min_separation_m`` at the flown pose (two spheres overlap exactly when the pair is closer than
the hard minimum separation), a small sphere at the desired pose and its name. The sphere's colour
says what the controller is doing: green optimal, amber not localized, red fallback, grey not run.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from showctl.records import LPStatus
from showctl.stage import Geofence, Stage

WORLD_FRAME = "world"

_GREEN = {"r": 0.15, "g": 0.75, "b": 0.3, "a": 0.55}
_AMBER = {"r": 1.0, "g": 0.7, "b": 0.0, "a": 0.7}
_RED = {"r": 0.9, "g": 0.1, "b": 0.1, "a": 0.8}
_GREY = {"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.5}
_DESIRED = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 0.7}
_LABEL = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
_OUTER = {"r": 1.0, "g": 0.2, "b": 0.2, "a": 1.0}
_INNER = {"r": 1.0, "g": 0.85, "b": 0.2, "a": 0.6}
_IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def yaw_to_quaternion_xyzw(yaw_rad: np.ndarray) -> np.ndarray:
    """(..., 4) Foxglove-ordered quaternions (x, y, z, w) of a CCW rotation ψ about +z."""
    half = 0.5 * np.asarray(yaw_rad, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def display_pose(true_pose: np.ndarray, est_pose: np.ndarray) -> np.ndarray:
    """(N, 4) the pose to show: the true pose of a drone where it is finite, else its estimate."""
    true_ok = np.all(np.isfinite(true_pose), axis=-1, keepdims=True)
    return np.where(true_ok, true_pose, est_pose)


def stamp(log_time_ns: int) -> dict[str, int]:
    """Foxglove ``time`` from nanoseconds."""
    sec, nsec = divmod(int(log_time_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _pose(p: np.ndarray, q: np.ndarray | None = None) -> dict[str, Any]:
    orientation = _IDENTITY_Q if q is None else {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}
    return {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}, "orientation": orientation}


def _entity(ts: dict[str, int], entity_id: str) -> dict[str, Any]:
    return {
        "timestamp": ts, "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    }


def _box_edges(fence: Geofence) -> list[dict[str, float]]:
    lo, hi = np.asarray(fence.min_m), np.asarray(fence.max_m)
    corners = [np.where([(k >> a) & 1 for a in range(3)], hi, lo) for k in range(8)]
    points = []
    for i in range(8):
        for a in range(3):
            j = i | (1 << a)
            if j != i:  # each of the 12 edges once, as a LINE_LIST pair
                points += [corners[i], corners[j]]
    return [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in points]


def _fence_lines(fence: Geofence, color: dict[str, float], thickness_px: float) -> dict[str, Any]:
    return {"type": 2, "pose": _pose(np.zeros(3)), "thickness": thickness_px, "scale_invariant": True,
            "points": _box_edges(fence), "color": color, "colors": [], "indices": []}


def status_colors(status: np.ndarray, localized: np.ndarray) -> list[dict[str, float]]:
    """One Foxglove colour per drone from its LP status and localization flag."""
    out = []
    for s, loc in zip(np.asarray(status).tolist(), np.asarray(localized).tolist()):
        if s == LPStatus.NOT_RUN:
            out.append(_GREY)
        elif s != LPStatus.OPTIMAL:
            out.append(_RED)
        elif not loc:
            out.append(_AMBER)
        else:
            out.append(_GREEN)
    return out


class SceneEncoder:
    """Encodes ``foxglove.SceneUpdate`` and ``foxglove.FrameTransforms`` JSON fast.

    A 500-drone scene through dicts and ``json.dumps`` took about 30 ms, longer than a 40 Hz tick;
    here each drone's constant text (id, name, sizes) is baked into a template once and only the
    numbers are formatted per message (0.1 mm, 1e-6 for quaternions), about 10× faster.

    Args:
        drone_names: N names.
        stage: for the sphere size (``min_separation_m``) and the fences.
    """

    def __init__(self, drone_names: tuple[str, ...] | list[str], stage: Stage) -> None:
        self.names = tuple(str(n) for n in drone_names)
        d = float(stage.min_separation_m)
        self._label_dz = 0.5 * d + 0.15
        empty = '"arrows":[],"cubes":[],"cylinders":[],"lines":[],"triangles":[],"models":[],"metadata":[]'
        size = f'{{"x":{d!r},"y":{d!r},"z":{d!r}}}'
        self._templates = []
        for name in self.names:
            eid = json.dumps(f"drone/{name}")
            label = json.dumps(name)
            head = (f'{{"timestamp":%(ts)s,"frame_id":"{WORLD_FRAME}","id":{eid},'
                    f'"lifetime":{{"sec":0,"nsec":0}},"frame_locked":false,{empty},"spheres":[')
            flown = (f'{{"pose":{{"position":{{"x":%(x).4f,"y":%(y).4f,"z":%(z).4f}},'
                     f'"orientation":{{"x":0.0,"y":0.0,"z":%(qz).6f,"w":%(qw).6f}}}},"size":{size},"color":%(color)s}}')
            desired = (',{"pose":{"position":{"x":%(dx).4f,"y":%(dy).4f,"z":%(dz).4f},'
                       '"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}},'
                       '"size":{"x":0.1,"y":0.1,"z":0.1},"color":' + json.dumps(_DESIRED) + "}")
            text = ('],"texts":[{"pose":{"position":{"x":%(x).4f,"y":%(y).4f,"z":%(lz).4f},'
                    '"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}},"billboard":true,"font_size":12.0,'
                    f'"scale_invariant":true,"color":{json.dumps(_LABEL)},"text":{label}}}]}}')
            self._templates.append((head + flown + desired + text, head + flown + text, eid))
        fence = _entity({"sec": 0, "nsec": 0}, "stage/geofence")
        fence["lines"] = [_fence_lines(stage.geofence, _OUTER, 2.0), _fence_lines(stage.inner_fence, _INNER, 1.0)]
        fence_json = json.dumps(fence, separators=(",", ":"))
        self._fence = fence_json.replace('"timestamp":{"sec":0,"nsec":0}', '"timestamp":%(ts)s', 1)
        self._colors = {id(c): json.dumps(c, separators=(",", ":")) for c in (_GREEN, _AMBER, _RED, _GREY)}

    def scene_update(self, log_time_ns: int, pose: np.ndarray, desired_pose: np.ndarray,
                     status: np.ndarray, localized: np.ndarray) -> bytes:
        """JSON of a ``foxglove.SceneUpdate``: one entity per drone plus one for the fences.

        Args:
            log_time_ns: message time.
            pose: (N, 4) flown pose (see :func:`display_pose`); a drone with a non-finite position
                is deleted from the scene for this message (an entity with NaN would not render).
            desired_pose: (N, 4) desired pose (its sphere is left out where not finite).
            status, localized: (N,) for the colour.
        """
        ts = json.dumps(stamp(log_time_ns), separators=(",", ":"))
        pose = np.asarray(pose, dtype=float)
        desired_pose = np.asarray(desired_pose, dtype=float)
        yaw = np.where(np.isfinite(pose[:, 3]), pose[:, 3], 0.0)
        qz, qw = np.sin(0.5 * yaw).tolist(), np.cos(0.5 * yaw).tolist()
        finite = np.all(np.isfinite(pose[:, :3]), axis=1).tolist()
        des_ok = np.all(np.isfinite(desired_pose[:, :3]), axis=1).tolist()
        colors = [self._colors[id(c)] for c in status_colors(status, localized)]
        p, dp = pose[:, :3].tolist(), desired_pose[:, :3].tolist()
        entities, deletions = [], []
        for i, (with_des, without_des, eid) in enumerate(self._templates):
            if not finite[i]:
                deletions.append(f'{{"timestamp":{ts},"type":0,"id":{eid}}}')
                continue
            x, y, z = p[i]
            values = {"ts": ts, "x": x, "y": y, "z": z, "qz": qz[i], "qw": qw[i], "color": colors[i],
                      "lz": z + self._label_dz}
            if des_ok[i]:
                values["dx"], values["dy"], values["dz"] = dp[i]
                entities.append(with_des % values)
            else:
                entities.append(without_des % values)
        entities.append(self._fence % {"ts": ts})
        return ('{"deletions":[' + ",".join(deletions) + '],"entities":[' + ",".join(entities) + "]}").encode()

    def frame_transforms(self, log_time_ns: int, pose: np.ndarray) -> bytes:
        """JSON of a ``foxglove.FrameTransforms`` for these drones (see :func:`encode_frame_transforms`)."""
        return encode_frame_transforms(log_time_ns, self.names, pose)


def encode_frame_transforms(log_time_ns: int, drone_names: tuple[str, ...] | list[str], pose: np.ndarray) -> bytes:
    """JSON of a ``foxglove.FrameTransforms``: ``world`` → ``drone/<name>`` where the pose is finite."""
    ts = json.dumps(stamp(log_time_ns), separators=(",", ":"))
    pose = np.asarray(pose, dtype=float)
    yaw = np.where(np.isfinite(pose[:, 3]), pose[:, 3], 0.0)
    qz, qw = np.sin(0.5 * yaw).tolist(), np.cos(0.5 * yaw).tolist()
    finite = np.all(np.isfinite(pose[:, :3]), axis=1).tolist()
    p = pose[:, :3].tolist()
    parts = []
    for i, name in enumerate(drone_names):
        if finite[i]:
            x, y, z = p[i]
            parts.append(f'{{"timestamp":{ts},"parent_frame_id":"{WORLD_FRAME}","child_frame_id":'
                         f'{json.dumps("drone/" + str(name))},"translation":{{"x":{x:.4f},"y":{y:.4f},"z":{z:.4f}}},'
                         f'"rotation":{{"x":0.0,"y":0.0,"z":{qz[i]:.6f},"w":{qw[i]:.6f}}}}}')
    return ('{"transforms":[' + ",".join(parts) + "]}").encode()


def scene_update(log_time_ns: int, drone_names: tuple[str, ...] | list[str], pose: np.ndarray,
                 desired_pose: np.ndarray, status: np.ndarray, localized: np.ndarray, stage: Stage) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` as a dict (see :class:`SceneEncoder`, which the writer uses)."""
    return json.loads(SceneEncoder(drone_names, stage).scene_update(log_time_ns, pose, desired_pose, status, localized))


def frame_transforms(log_time_ns: int, drone_names: tuple[str, ...] | list[str], pose: np.ndarray) -> dict[str, Any]:
    """A ``foxglove.FrameTransforms`` as a dict."""
    return json.loads(encode_frame_transforms(log_time_ns, drone_names, pose))
