"""What a showctl flight log holds: topics, schema names, JSON Schemas and the array encoding.

A log is one MCAP file (see ``docs/flightlog.md``):

==================  ========================  ==================================================
topic               schema (jsonschema)       one message per
==================  ========================  ==================================================
``/showctl/tick``   ``showctl.TickRecord``    control tick, all N drones (40 Hz)
``/showctl/events`` ``showctl.Event``         event
``/showctl/scene``  ``foxglove.SceneUpdate``  display tick (10 Hz): one entity per drone + fence
``/showctl/tf``     ``foxglove.FrameTransforms``  display tick: ``world`` → ``drone/<name>``
==================  ========================  ==================================================

plus an attachment ``compiled_show.json`` (``CompiledShow.to_dict``) and two metadata records,
``showctl.run_config`` (the run configuration) and ``showctl.log`` (format version, show name
and hash, time origin). Each of the three is written twice, one copy after the other, and each
copy is checksummed (the attachment by MCAP's own CRC, a metadata record by its ``crc32`` entry,
:func:`metadata_checksum`): one damaged byte can spoil one copy, and the reader takes the first
copy that checks.

**Array encoding (Decision).** Per-drone arrays in a tick message are JSON objects
``{"dtype": "<f8", "shape": [N, 4], "data": "<base64 of the little-endian bytes>"}``, the way
Foxglove's own JSON encoding carries ``bytes`` fields. Measured for 50 drones: a tick as JSON
numbers is 40 kB and 0.7 ms to parse (8 s for a 5-minute log, and 2.2 ms per tick to write);
as base64 it is 22 kB and about 0.08 ms to parse, exact to the bit, NaN included. The reader
also accepts plain JSON lists (``null`` for NaN) for any field, for hand-written or other
producers' logs. A few per-tick scalars go out as plain numbers under ``summary`` so that
Foxglove's Plot panel can graph them.
"""

from __future__ import annotations

import base64
import json
import zlib
from dataclasses import fields
from typing import Any

import numpy as np

from showctl.errors import LogError
from showctl.records import VEHICLE_STATUS_FIELDS, TickRecord

FORMAT_NAME = "showctl.flightlog"
FORMAT_VERSION = 1

TOPIC_TICK = "/showctl/tick"
TOPIC_EVENTS = "/showctl/events"
TOPIC_SCENE = "/showctl/scene"
TOPIC_TF = "/showctl/tf"

SCHEMA_TICK = "showctl.TickRecord"
SCHEMA_EVENT = "showctl.Event"
SCHEMA_SCENE = "foxglove.SceneUpdate"
SCHEMA_TF = "foxglove.FrameTransforms"

ATTACHMENT_SHOW = "compiled_show.json"
METADATA_CONFIG = "showctl.run_config"
METADATA_LOG = "showctl.log"

COPIES = 2
"""Copies written of the show attachment and of each metadata record (each checksummed)."""
METADATA_CRC_KEY = "crc32"
"""Metadata entry holding :func:`metadata_checksum` of the record's other entries."""
EVENT_GAP_KEY = "log_gap"
"""``Event.data`` key of the writer's own note that it dropped records (its buffer was full):
``{"after_s", "before_s", "ticks", "events"}``; ``after_s`` is null when no tick came before."""

TICK_SCALAR_FIELDS = ("tick", "t_s", "deadline_missed")
"""TickRecord fields that are one value per tick (not per drone)."""

TICK_ARRAY_FIELDS: tuple[str, ...] = tuple(
    f.name for f in fields(TickRecord) if f.name not in TICK_SCALAR_FIELDS
)
"""TickRecord fields that hold one row per drone, in dataclass order."""

_INT_FIELDS = ("status", "active", "n_constraints", "mode", "vehicle_mode", "armed", "estimator_ok")
OPTIONAL_TICK_FIELDS: tuple[str, ...] = VEHICLE_STATUS_FIELDS
"""Array fields a tick may lack (logs written before them): read as unknown (−1, NaN)."""
_BOOL_FIELDS = ("localized",)

FIELD_TRAILING_SHAPE: dict[str, tuple[int, ...]] = {
    name: ((4,) if name.endswith(("_pose", "_velocity")) or name in ("command",) else ())
    for name in TICK_ARRAY_FIELDS
}
"""Shape of one drone's row for every array field: (4,) for poses, velocities, commands."""


def storage_dtype(name: str, float_dtype: str = "<f8") -> np.dtype:
    """The little-endian dtype a field is stored with in the log."""
    if name in _BOOL_FIELDS:
        return np.dtype("|b1")
    if name in _INT_FIELDS:
        return np.dtype("<i4")
    return np.dtype(float_dtype)


def memory_dtype(name: str) -> np.dtype:
    """The dtype a field has in memory (as :meth:`TickRecord.from_json_dict` makes it)."""
    if name in _BOOL_FIELDS:
        return np.dtype(bool)
    if name in _INT_FIELDS:
        return np.dtype(np.int64)
    return np.dtype(float)


# --- array encoding ------------------------------------------------------------------------
def encode_array(a: np.ndarray, dtype: np.dtype) -> dict[str, Any]:
    """``{"dtype", "shape", "data"}`` with the array's little-endian bytes in base64."""
    arr = np.ascontiguousarray(np.asarray(a).astype(dtype, copy=False))
    return {"dtype": dtype.str, "shape": list(arr.shape), "data": base64.b64encode(arr.tobytes()).decode("ascii")}


def decode_array(value: Any, name: str = "?") -> np.ndarray:
    """Inverse of :func:`encode_array`; also takes a plain JSON list (``None`` read as NaN)."""
    if isinstance(value, dict):
        try:
            dt = np.dtype(value["dtype"])
            raw = base64.b64decode(value["data"])
            return np.frombuffer(raw, dtype=dt).reshape(value["shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(f"field {name!r} of a tick is not a valid encoded array: {exc}") from None
    return _plain_array(value, name)


def _plain_array(value: Any, name: str) -> np.ndarray:
    if name in _BOOL_FIELDS:
        return np.asarray(value, dtype=bool)
    if name in _INT_FIELDS:
        return np.asarray(value, dtype=np.int64)
    return np.asarray(_none_to_nan(value), dtype=float)


def _none_to_nan(x: Any) -> Any:
    if isinstance(x, list):
        return [_none_to_nan(v) for v in x]
    return float("nan") if x is None else x


# --- JSON Schemas ---------------------------------------------------------------------------
_ENCODED_ARRAY = {
    "type": "object",
    "description": "A numpy array: little-endian bytes in base64 (or a plain nested JSON list).",
    "properties": {
        "dtype": {"type": "string", "description": "numpy dtype string, e.g. <f8, <i4, |b1"},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["dtype", "shape", "data"],
}

_FIELD_DOCS = {
    "true_pose": "(N, 4) ground truth [x y z yaw] (m, rad), NaN when unknown",
    "true_velocity": "(N, 4) ground-truth velocity (m/s, rad/s), NaN when unknown",
    "est_pose": "(N, 4) estimated pose the controllers used",
    "est_velocity": "(N, 4) estimated velocity",
    "pose_age_s": "(N,) age of the freshest localization pose, s",
    "localized": "(N,) pose fresher than the localization timeout",
    "desired_pose": "(N, 4) pose from the compiled trajectory",
    "desired_velocity": "(N, 4) velocity from the compiled trajectory",
    "command": "(N, 4) command sent (attitude or velocity mode)",
    "lp_velocity": "(N, 4) the LP's velocity v",
    "status": "(N,) LPStatus values",
    "active": "(N,) Active bit flags",
    "objective": "(N,) LP objective, NaN for fallbacks",
    "max_slack": "(N,) largest soft-constraint slack",
    "n_constraints": "(N,) soft constraints built",
    "solve_time_s": "(N,) wall time to build and solve the LP, s",
    "mode": "(N,) DroneMode values",
    "nearest_m": "(N,) distance to the nearest other drone, m",
    "vehicle_mode": "(N,) the autopilot's flight mode (ArduCopter custom mode), -1 unknown (optional)",
    "armed": "(N,) 1 armed, 0 disarmed, -1 unknown (optional)",
    "estimator_ok": "(N,) 1 the autopilot's estimator vouches for a position, 0 not, -1 unknown (optional)",
    "battery_frac": "(N,) remaining battery in [0, 1], NaN unknown (optional)",
}

TICK_JSON_SCHEMA: dict[str, Any] = {
    "title": SCHEMA_TICK,
    "description": "One control tick for all N drones (showctl.records.TickRecord).",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "minimum": 0},
        "t_s": {"type": "number", "description": "show time, s"},
        "deadline_missed": {"type": "boolean"},
        "n_drones": {"type": "integer", "minimum": 0},
        "summary": {
            "type": "object",
            "description": "plain numbers for plotting: min_nearest_m, n_localized, n_fallback, max_solve_time_s",
            "additionalProperties": {"type": ["number", "null"]},
        },
        "arrays": {
            "type": "object",
            "properties": {
                name: {
                    "description": _FIELD_DOCS.get(name, ""),
                    "anyOf": [_ENCODED_ARRAY, {"type": "array"}],
                }
                for name in TICK_ARRAY_FIELDS
            },
            "required": [n for n in TICK_ARRAY_FIELDS if n not in OPTIONAL_TICK_FIELDS],
        },
    },
    "required": ["tick", "t_s", "arrays"],
}

EVENT_JSON_SCHEMA: dict[str, Any] = {
    "title": SCHEMA_EVENT,
    "description": "Something worth telling the crew about (showctl.records.Event).",
    "type": "object",
    "properties": {
        "t_s": {"type": "number"},
        "kind": {"type": "string", "description": "EventKind name"},
        "drones": {"type": "array", "items": {"type": "integer"}},
        "drone_names": {"type": "array", "items": {"type": "string"}},
        "message": {"type": "string"},
        "value": {"type": ["number", "null"]},
        "limit": {"type": ["number", "null"]},
        "data": {"type": "object"},
    },
    "required": ["t_s", "kind"],
}


# Foxglove schemas: the real names and shapes (foxglove/foxglove-sdk schemas/jsonschema/*.json),
# trimmed of descriptions and of the optional fields showctl does not write.
def _num() -> dict[str, Any]:
    return {"type": "number"}


def _obj(title: str | None, props: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "required": list(props)}
    if title:
        out["title"] = title
    return out


_TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0},
                      "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
_DURATION = _obj("duration", {"sec": {"type": "integer"},
                              "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
_VEC3 = _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})
_POINT3 = _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})
_QUAT = _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


def _arr(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_ARROW = _obj("foxglove.ArrowPrimitive", {"pose": _POSE, "shaft_length": _num(), "shaft_diameter": _num(),
                                          "head_length": _num(), "head_diameter": _num(), "color": _COLOR})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {"pose": _POSE, "size": _VEC3, "bottom_scale": _num(),
                                                "top_scale": _num(), "color": _COLOR})
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "oneOf": [
        {"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1}, {"title": "LINE_LIST", "const": 2}]},
    "pose": _POSE, "thickness": _num(), "scale_invariant": {"type": "boolean"},
    "points": _arr(_POINT3), "color": _COLOR, "colors": _arr(_COLOR),
    "indices": _arr({"type": "integer", "minimum": 0}),
})
_TRIANGLES = _obj("foxglove.TriangleListPrimitive", {"pose": _POSE, "points": _arr(_POINT3), "color": _COLOR,
                                                     "colors": _arr(_COLOR),
                                                     "indices": _arr({"type": "integer", "minimum": 0})})
_TEXT = _obj("foxglove.TextPrimitive", {"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _num(),
                                        "scale_invariant": {"type": "boolean"}, "color": _COLOR,
                                        "text": {"type": "string"}})
_MODEL = _obj("foxglove.ModelPrimitive", {"pose": _POSE, "scale": _VEC3, "color": _COLOR,
                                          "override_color": {"type": "boolean"}, "url": {"type": "string"},
                                          "media_type": {"type": "string"},
                                          "data": {"type": "string", "contentEncoding": "base64"}})
_KV = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _DURATION,
    "frame_locked": {"type": "boolean"}, "metadata": _arr(_KV), "arrows": _arr(_ARROW), "cubes": _arr(_CUBE),
    "spheres": _arr(_SPHERE), "cylinders": _arr(_CYLINDER), "lines": _arr(_LINE),
    "triangles": _arr(_TRIANGLES), "texts": _arr(_TEXT), "models": _arr(_MODEL),
})
_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": _TIME,
    "type": {"title": "foxglove.SceneEntityDeletionType",
             "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
    "id": {"type": "string"},
})

SCENE_UPDATE_JSON_SCHEMA: dict[str, Any] = {
    "title": SCHEMA_SCENE,
    "description": "An update to the entities displayed in a 3D scene",
    **_obj(None, {"deletions": _arr(_DELETION), "entities": _arr(_ENTITY)}),
}

_FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
    "translation": _VEC3, "rotation": _QUAT,
})
FRAME_TRANSFORMS_JSON_SCHEMA: dict[str, Any] = {
    "title": SCHEMA_TF,
    "description": "An array of FrameTransform messages",
    **_obj(None, {"transforms": _arr(_FRAME_TRANSFORM)}),
}

SCHEMAS: dict[str, dict[str, Any]] = {
    SCHEMA_TICK: TICK_JSON_SCHEMA,
    SCHEMA_EVENT: EVENT_JSON_SCHEMA,
    SCHEMA_SCENE: SCENE_UPDATE_JSON_SCHEMA,
    SCHEMA_TF: FRAME_TRANSFORMS_JSON_SCHEMA,
}
"""JSON Schema of every schema name a showctl log registers."""


def schema_bytes(name: str) -> bytes:
    """The JSON Schema text registered for ``name``."""
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()


def metadata_checksum(entries: dict[str, str]) -> str:
    """CRC32 (8 hex digits) of a metadata record's entries, its own ``crc32`` entry left out.

    Computed over the canonical JSON of the entries (keys sorted, no spaces), so the order the
    MCAP map is stored in does not matter.
    """
    body = {k: v for k, v in entries.items() if k != METADATA_CRC_KEY}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return f"{zlib.crc32(text.encode('utf-8')):08x}"


def with_checksum(entries: dict[str, str]) -> dict[str, str]:
    """The entries with their ``crc32`` entry added."""
    return {**entries, METADATA_CRC_KEY: metadata_checksum(entries)}


def metadata_intact(entries: dict[str, str]) -> bool | None:
    """True when a record's ``crc32`` entry matches, False when it does not, None without one
    (logs written before checksums)."""
    crc = entries.get(METADATA_CRC_KEY)
    if crc is None:
        return None
    return crc == metadata_checksum(entries)
