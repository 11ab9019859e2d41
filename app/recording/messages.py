"""What a recording holds: its topics, the project's own messages (``viewpoint.*``) and their JSON Schemas.

``FORMAT_VERSION`` is the layout of the topics below; a reader refuses a file of a newer version with one line.

Topics (run time t s is log time ``epoch_ns + t·1e9``; the table with each message's content is in
docs/architecture.md, "Recordings"):

* ``/cycle`` (``viewpoint.Cycle``), every control cycle: the snapshot less its arrays (pose, estimate, decision,
  command, timings, truth, link and battery, settings, E-STOP), the bearings with their scores, the vision summary;
* ``/robot/pose``, ``/target/estimate``, ``/target/truth`` (``foxglove.PoseInFrame``), ``/tf``
  (``foxglove.FrameTransform``) and ``/scene`` (``foxglove.SceneUpdate``), every cycle, finite values only;
* ``/plan`` (``viewpoint.Plan``) and ``/plan/fields`` (``foxglove.Grid``, the same sequence number), a new plan at
  most ``grid_hz``;
* ``/map`` (``foxglove.Grid``, sequence = map version), at the start and after every edit;
* ``/camera/stationary``, ``/camera/mobile`` (``foxglove.CompressedImage``, JPEG), at most ``camera_hz``, each
  with ``/camera/<name>/overlay`` (``viewpoint.CameraOverlay``) at the same log time and sequence: the boxes and
  score map the live console draws over that view (a recording without them replays without overlays);
* ``/events`` (``foxglove.Log``), every event-log entry and the recorder's own stop.
"""

from __future__ import annotations

import base64
import functools
import json
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from app.pipeline import Snapshot
from app.recording import codec, foxglove
from app.recording.images import MAX_SIDE_PX, decode_bounded
from core.messages import Bearing
from core.scene import Ordering

#: The topic layout written; bump it when a topic's meaning or a message's fields change incompatibly.
FORMAT_VERSION = 1

#: Snapshot fields not in ``viewpoint.Cycle``: the plan and the map travel on their own topics (``/plan``, ``/map``).
SNAPSHOT_ARRAYS = frozenset({"plan", "occupied"})


@dataclass(frozen=True, slots=True)
class VisionSummary:
    """The vision stage's state in a cycle: the mobile search's ``state``, its ``reason``, the best window's match
    ``best_score`` (None before any search), the acquisitions so far and whether each camera's frame was usable."""

    state: str
    reason: str
    best_score: float | None
    acquisitions: int
    stationary_ok: bool
    mobile_ok: bool


@dataclass(frozen=True, slots=True)
class CycleExtras:
    """What a ``/cycle`` message holds besides the snapshot: the plan it used (stamp, s; None before the first),
    this cycle's bearings (with their match scores) and the vision summary (None on simulated bearings)."""

    plan_stamp: float | None
    stationary: Bearing | None
    mobile: Bearing | None
    vision: VisionSummary | None


@dataclass(frozen=True, slots=True)
class ObjectiveRecord:
    """One solved objective of a plan: its ``role`` (``dominant``, ``subordinate``, ``subordinate_within``: the
    prefix of its ``/plan/fields`` fields) and its objective ``name``."""

    role: str
    name: str


@dataclass(frozen=True, slots=True)
class PlanRecord:
    """A ``/plan`` message: the plan's stamp (s), target (world m), ordering, objectives, sweeps and convergence."""

    stamp: float
    target: tuple[float, float]
    ordering: Ordering
    objectives: tuple[ObjectiveRecord, ...]
    sweeps: dict[str, int]
    converged: bool


ROLES = ("dominant", "subordinate", "subordinate_within")

#: A box in a panorama's pixels: (x, y, w, h); it may run past the right edge (the 360° seam).
PixelBox = tuple[int, int, int, int]


@dataclass(frozen=True, slots=True)
class CameraOverlay:
    """What the live console draws over one camera view (``app.console.layers.draw_camera_view``), in the recorded
    frame's pixels: ``detection`` the stationary motion blob or tracked window, ``search`` the robot camera's search
    area, ``best`` its best window, ``score_map`` the match score of each window over the search area as a base64
    PNG of its heat-map levels (the scores scaled from their minimum to their maximum onto 0-255, the 256 levels the
    heat map has; None without a search): raw float scores made these messages half a recording."""

    detection: PixelBox | None
    search: PixelBox | None
    best: PixelBox | None
    score_map: str | None

    def fits(self, width: int, height: int) -> bool:
        """Whether every box lies on a ``width`` × ``height`` px view (starting on it, no wider or taller than it;
        it may run past the right edge, the seam). The live console's always do; a crafted file's need not, and a
        box 10^12 px wide would have the view allocate terabytes."""
        return all(box is None or (0 <= box[0] < width and 0 <= box[1] < height and 0 <= box[2] <= width
                                   and 0 <= box[3] <= height - box[1])
                   for box in (self.detection, self.search, self.best))


def cycle_message(snap: Snapshot, extras: CycleExtras) -> dict[str, Any]:
    return {"snapshot": codec.encode(snap, Snapshot, SNAPSHOT_ARRAYS), **codec.encode(extras, CycleExtras)}


@functools.cache
def project_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schemas of the ``viewpoint.*`` messages, derived from the dataclasses they encode."""
    extras = codec.schema(CycleExtras)
    cycle = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "viewpoint.Cycle",
        "type": "object",
        "properties": {"snapshot": codec.schema(Snapshot, SNAPSHOT_ARRAYS, title="viewpoint.Snapshot"),
                       **extras["properties"]},
        "required": ["snapshot", *extras["required"]],
        "additionalProperties": False,
    }
    plan = codec.schema(PlanRecord, title="viewpoint.Plan") | {"$schema": cycle["$schema"]}
    overlay = codec.schema(CameraOverlay, title="viewpoint.CameraOverlay") | {"$schema": cycle["$schema"]}
    return {"viewpoint.Cycle": cycle, "viewpoint.Plan": plan, "viewpoint.CameraOverlay": overlay}


def all_schemas() -> dict[str, dict[str, Any]]:
    """Every schema a recording may use, by name."""
    return {**{k: v | {"$schema": "https://json-schema.org/draft/2020-12/schema"} for k, v in
               foxglove.SCHEMAS.items()}, **project_schemas()}


#: topic -> schema name.
TOPICS: dict[str, str] = {
    "/cycle": "viewpoint.Cycle",
    "/robot/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/target/estimate": "foxglove.PoseInFrame",
    "/target/truth": "foxglove.PoseInFrame",
    "/scene": "foxglove.SceneUpdate",
    "/plan": "viewpoint.Plan",
    "/plan/fields": "foxglove.Grid",
    "/map": "foxglove.Grid",
    "/camera/stationary": "foxglove.CompressedImage",
    "/camera/mobile": "foxglove.CompressedImage",
    "/camera/stationary/overlay": "viewpoint.CameraOverlay",
    "/camera/mobile/overlay": "viewpoint.CameraOverlay",
    "/events": "foxglove.Log",
}


def dumps(message: dict[str, Any]) -> bytes:
    """A message as compact UTF-8 JSON; a non-finite float that reached here is a bug (the builders skip them)."""
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")


def heat_levels_png(scores: np.ndarray) -> str:
    """A score map (float (ny, nx)) as the base64 PNG of its heat-map levels (uint8, minimum 0, maximum 255)."""
    s = np.nan_to_num(np.asarray(scores, dtype=np.float32))
    lo, hi = float(s.min()), float(s.max())
    levels = np.zeros(s.shape, np.uint8) if hi <= lo else np.round((s - lo) * (255.0 / (hi - lo))).astype(np.uint8)
    ok, png = cv2.imencode(".png", levels)
    if not ok:
        raise ValueError(f"a score map of shape {s.shape} does not encode as PNG")
    return base64.b64encode(png.tobytes()).decode("ascii")


def heat_levels(data: str) -> np.ndarray:
    """The heat-map levels (float32 (ny, nx), 0-255) of ``heat_levels_png``'s string; ValueError if it is not one."""
    image = decode_bounded(base64.b64decode(data, validate=True), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"not a PNG of heat-map levels (at most {MAX_SIDE_PX} px a side)")
    return image.astype(np.float32)
