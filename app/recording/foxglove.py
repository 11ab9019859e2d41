"""Foxglove's well-known message schemas that the recorder writes, as JSON Schemas, and builders of their messages.

Written from Foxglove's public schema documentation (docs.foxglove.dev, "Message schemas"): the schema names must be
exactly these (``foxglove.PoseInFrame`` ...) for Foxglove to recognise them. In the JSON encoding, ``time`` is
``{"sec", "nsec"}``, ``bytes`` are base64 strings and enums are their integer values. Only the parts the recorder
uses are constrained; Foxglove's own fields are all present in every message written.

Frames: ``world`` is the map frame (x right, y up, z up, metres); ``base_link`` the robot; ``stationary_camera``
the fixed camera. A yaw ``θ`` is the quaternion ``(0, 0, sin θ/2, cos θ/2)``.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

WORLD = "world"

_UINT32 = {"type": "integer", "minimum": 0, "maximum": 2**32 - 1}
_NUMBER = {"type": "number"}
TIME: dict[str, Any] = {
    "type": "object", "title": "time",
    "properties": {"sec": _UINT32, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
    "required": ["sec", "nsec"],
}
DURATION: dict[str, Any] = {
    "type": "object", "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
    "required": ["sec", "nsec"],
}


def _object(title: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties, "required": list(properties)}


VECTOR2 = _object("foxglove.Vector2", {"x": _NUMBER, "y": _NUMBER})
VECTOR3 = _object("foxglove.Vector3", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER})
QUATERNION = _object("foxglove.Quaternion", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER})
POSE = _object("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
COLOR = _object("foxglove.Color", {k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"})
_BYTES = {"type": "string", "contentEncoding": "base64"}

POSE_IN_FRAME = _object("foxglove.PoseInFrame", {"timestamp": TIME, "frame_id": {"type": "string"}, "pose": POSE})
FRAME_TRANSFORM = _object("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
    "translation": VECTOR3, "rotation": QUATERNION,
})
COMPRESSED_IMAGE = _object("foxglove.CompressedImage", {
    "timestamp": TIME, "frame_id": {"type": "string"}, "data": _BYTES,
    "format": {"enum": ["jpeg", "png", "webp", "avif"]},
})
#: NumericType values (PackedElementField.type).
NUMERIC_TYPE = {"uint8": 1, "int8": 2, "uint16": 3, "int16": 4, "uint32": 5, "int32": 6, "float32": 7, "float64": 8}
PACKED_ELEMENT_FIELD = _object("foxglove.PackedElementField", {
    "name": {"type": "string"}, "offset": _UINT32, "type": {"enum": sorted(NUMERIC_TYPE.values())},
})
GRID = _object("foxglove.Grid", {
    "timestamp": TIME, "frame_id": {"type": "string"}, "pose": POSE, "column_count": _UINT32, "cell_size": VECTOR2,
    "row_stride": _UINT32, "cell_stride": _UINT32, "fields": {"type": "array", "items": PACKED_ELEMENT_FIELD},
    "data": _BYTES,
})
#: Log levels (foxglove.Log.level).
LOG_LEVEL = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG = _object("foxglove.Log", {
    "timestamp": TIME, "level": {"enum": sorted(LOG_LEVEL.values())}, "message": {"type": "string"},
    "name": {"type": "string"}, "file": {"type": "string"}, "line": _UINT32,
})
_SPHERE = _object("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
_CUBE = _object("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
_LINE = _object("foxglove.LinePrimitive", {
    "type": {"enum": [0, 1, 2]}, "pose": POSE, "thickness": {"type": "number", "minimum": 0},
    "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": VECTOR3}, "color": COLOR,
    "colors": {"type": "array", "items": COLOR}, "indices": {"type": "array", "items": _UINT32},
})
_TEXT = _object("foxglove.TextPrimitive", {
    "pose": POSE, "billboard": {"type": "boolean"}, "font_size": {"type": "number", "minimum": 0},
    "scale_invariant": {"type": "boolean"}, "color": COLOR, "text": {"type": "string"},
})
_UNUSED = {"type": "array", "maxItems": 0}  # primitives the recorder never draws (arrows, cylinders, ...)
SCENE_ENTITY = _object("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": DURATION,
    "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _object("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                                             "value": {"type": "string"}})},
    "arrows": _UNUSED, "cubes": {"type": "array", "items": _CUBE}, "spheres": {"type": "array", "items": _SPHERE},
    "cylinders": _UNUSED, "lines": {"type": "array", "items": _LINE}, "triangles": _UNUSED,
    "texts": {"type": "array", "items": _TEXT}, "models": _UNUSED,
})
SCENE_UPDATE = _object("foxglove.SceneUpdate", {
    "deletions": {"type": "array", "items": _object("foxglove.SceneEntityDeletion", {
        "timestamp": TIME, "type": {"enum": [0, 1]}, "id": {"type": "string"}})},
    "entities": {"type": "array", "items": SCENE_ENTITY},
})

SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for s in (
    POSE_IN_FRAME, FRAME_TRANSFORM, COMPRESSED_IMAGE, GRID, LOG, SCENE_UPDATE)}


# ---- builders (every number they take is finite: the caller skips what is not)


def time_of(ns: int) -> dict[str, int]:
    """A Foxglove ``time`` from nanoseconds since the Unix epoch (clamped at 0)."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def pose_in_frame(ns: int, x: float, y: float, yaw: float) -> dict[str, Any]:
    return {"timestamp": time_of(ns), "frame_id": WORLD, "pose": pose(x, y, yaw)}


def frame_transform(ns: int, child: str, x: float, y: float, yaw: float) -> dict[str, Any]:
    p = pose(x, y, yaw)
    return {"timestamp": time_of(ns), "parent_frame_id": WORLD, "child_frame_id": child,
            "translation": p["position"], "rotation": p["orientation"]}


def compressed_image(ns: int, frame_id: str, jpeg: bytes) -> dict[str, Any]:
    return {"timestamp": time_of(ns), "frame_id": frame_id, "data": base64.b64encode(jpeg).decode("ascii"),
            "format": "jpeg"}


def log(ns: int, level: str, message: str, name: str) -> dict[str, Any]:
    return {"timestamp": time_of(ns), "level": LOG_LEVEL[level], "message": message, "name": name, "file": "",
            "line": 0}


def grid(ns: int, origin: tuple[float, float], resolution: float, cells: np.ndarray) -> dict[str, Any]:
    """A Grid of the structured array ``cells`` ((ny, nx), one numpy field per Grid field, packed, little-endian),
    its corner at ``origin`` (world m), cells ``resolution`` m square; row iy is y = oy + iy·res (the map's layout)."""
    nx = cells.shape[1]
    dtype = cells.dtype
    assert dtype.fields is not None
    fields = [{"name": name, "offset": int(spec[1]), "type": NUMERIC_TYPE[np.dtype(spec[0]).name]}
              for name, spec in dtype.fields.items()]
    data = np.ascontiguousarray(cells).tobytes()
    return {"timestamp": time_of(ns), "frame_id": WORLD, "pose": pose(origin[0], origin[1]), "column_count": nx,
            "cell_size": {"x": resolution, "y": resolution}, "row_stride": nx * dtype.itemsize,
            "cell_stride": dtype.itemsize, "fields": fields, "data": base64.b64encode(data).decode("ascii")}


def grid_cells(message: dict[str, Any]) -> np.ndarray:
    """The structured array (ny, nx) a :func:`grid` message holds (ValueError if its layout is inconsistent)."""
    names = [f["name"] for f in message["fields"]]
    kinds = {v: k for k, v in NUMERIC_TYPE.items()}
    formats = ["<" + np.dtype(kinds[f["type"]]).str[1:] for f in message["fields"]]
    dtype = np.dtype({"names": names, "formats": formats, "offsets": [f["offset"] for f in message["fields"]],
                      "itemsize": message["cell_stride"]})
    data = base64.b64decode(message["data"], validate=True)
    nx = int(message["column_count"])
    if nx <= 0 or message["row_stride"] != nx * dtype.itemsize or len(data) % message["row_stride"]:
        raise ValueError("grid layout does not match its data")
    return np.frombuffer(data, dtype=dtype).reshape(-1, nx)


def entity(ns: int, ident: str, *, spheres: Sequence[dict[str, Any]] = (), cubes: Sequence[dict[str, Any]] = (),
           lines: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """A SceneEntity in the world frame that stays until replaced (same ``ident``)."""
    return {"timestamp": time_of(ns), "frame_id": WORLD, "id": ident, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": [], "cubes": list(cubes), "spheres": list(spheres),
            "cylinders": [], "lines": list(lines), "triangles": [], "texts": [], "models": []}


def sphere(x: float, y: float, sx: float, sy: float, yaw: float, rgba: dict[str, float]) -> dict[str, Any]:
    return {"pose": pose(x, y, yaw), "size": {"x": sx, "y": sy, "z": 0.05}, "color": rgba}


def cube(x: float, y: float, yaw: float, length: float, width: float, rgba: dict[str, float]) -> dict[str, Any]:
    return {"pose": pose(x, y, yaw, 0.15), "size": {"x": length, "y": width, "z": 0.3}, "color": rgba}


def line(points: list[tuple[float, float]], rgba: dict[str, float], thickness: float = 0.03) -> dict[str, Any]:
    return {"type": 0, "pose": pose(0.0, 0.0), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": x, "y": y, "z": 0.1} for x, y in points], "color": rgba, "colors": [], "indices": []}
