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
* ``/camera/stationary``, ``/camera/mobile`` (``foxglove.CompressedImage``, JPEG), at most ``camera_hz``;
* ``/events`` (``foxglove.Log``), every event-log entry and the recorder's own stop.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from typing import Any

from app.pipeline import Snapshot
from app.recording import codec, foxglove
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
    return {"viewpoint.Cycle": cycle, "viewpoint.Plan": plan}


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
    "/events": "foxglove.Log",
}


def dumps(message: dict[str, Any]) -> bytes:
    """A message as compact UTF-8 JSON; a non-finite float that reached here is a bug (the builders skip them)."""
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")
