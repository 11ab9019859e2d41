"""Reading a run back: ``open_recording`` (a run directory or its ``run.mcap``), then ``snapshots`` and
``camera_frames``.

A file cut short (a ``kill -9``, a full disk) reads up to its last complete chunk: the reader goes through the
records in order (``mcap``'s stream reader) and stops at the first incomplete one, so it needs neither the summary
nor the footer. A file of a newer ``FORMAT_VERSION`` than this code writes is refused with one line.

``snapshots`` rebuilds each recorded control cycle's ``app.pipeline.Snapshot``: the fields of ``/cycle`` decoded
to the very values recorded (floats exact, tuples, enums), with ``occupied`` the ``/map`` of its map version and
``plan`` the latest ``/plan`` recorded at or before it (plans are recorded at their own lower rate, so this may be
older than the live snapshot's).
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from app.pipeline import Snapshot
from app.recording import codec
from app.recording import foxglove as fg
from app.recording.images import decode_bounded
from app.recording.messages import FORMAT_VERSION, ROLES, SNAPSHOT_ARRAYS, CameraOverlay, PlanRecord, heat_levels
from app.recording.run import EVENTS_NAME, MCAP_NAME, METRICS_NAME, SCENE_NAME
from core.compose import SolvedObjective
from core.errors import ViewpointError
from core.planner import Plan


@dataclass(frozen=True, slots=True)
class Recording:
    """An opened run: its ``run.mcap`` path, format version, the scene text as it was at the start, the headless
    ``metrics`` (None for a console run or a run cut short), the event-log entries (each with ``run_s``, its run
    time in s, when the recording holds it: entries logged before recording began have none), and the run times
    (s) of the first and last recorded control cycles (0, 0 when none was recorded)."""

    path: Path
    format_version: int
    scene_text: str
    metrics: dict | None
    events: tuple[dict, ...]
    start_s: float
    end_s: float


#: What a record that ends early raises inside mcap's stream reader (struct.error: a header cut short).
_TRUNCATED = (McapError, struct.error, EOFError, ValueError)


def _records(path: Path) -> Iterator[Any]:
    """The file's records in order, the chunks opened; stops quietly where the file was cut short."""
    with path.open("rb") as stream:
        yield from _stream_records(stream)


def _stream_records(stream: BinaryIO) -> Iterator[Any]:
    reader = StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=True)
    try:
        yield from reader.records
    except _TRUNCATED:
        return
    except Exception as exc:  # zstd's own error for a cut chunk, and any other damage: the file ends there
        if type(exc).__module__.startswith(("zstandard", "lz4", "mcap")):
            return
        raise


def _mcap_path(path: str | Path) -> Path:
    p = Path(path)
    return p / MCAP_NAME if p.is_dir() else p


def open_recording(path: str | Path) -> Recording:
    """Open a run directory or its ``run.mcap``. One-line ViewpointError if it is missing, not a recording, or from a
    newer format version."""
    mcap = _mcap_path(path)
    version: int | None = None
    metadata: dict[str, str] = {}
    scene = ""
    first = last = None
    log_events: list[dict] = []
    try:
        channels: dict[int, str] = {}
        for record in _records(mcap):
            if isinstance(record, Metadata) and record.name == "viewpoint":
                metadata = dict(record.metadata)
                version = _version(mcap, metadata)
            elif isinstance(record, Attachment) and record.name == SCENE_NAME:
                scene = record.data.decode("utf-8", errors="replace")
            elif isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic == "/cycle":
                    stamp = codec.decode(json.loads(record.data)["snapshot"]["stamp"], float)
                    first = stamp if first is None else first
                    last = stamp
                elif topic == "/events":
                    entry = json.loads(record.data)
                    entry["log_time"] = record.log_time
                    log_events.append(entry)
    except FileNotFoundError:
        raise ViewpointError(f"{mcap}: no recording there (no {MCAP_NAME})") from None
    except (OSError, json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise ViewpointError(f"{mcap}: not a readable recording ({type(exc).__name__}: {exc})") from None
    if version is None:
        raise ViewpointError(f"{mcap}: not a viewpoint recording (no 'viewpoint' metadata record)")
    directory = mcap.parent
    scene = _read_text(directory / SCENE_NAME) or scene
    epoch = _int(metadata.get("epoch_ns", "0"))
    recorded = [{"kind": e["name"].removeprefix("viewpoint."), "message": e["message"],
                 "run_s": (e["log_time"] - epoch) / 1e9} for e in log_events]
    logged = _read_events(directory / EVENTS_NAME)
    # No event log beside it: the recording's own copy (kind, message, run time). Else the log's entries (every
    # field), each given the run time of its copy in the recording where there is one.
    events = tuple(recorded) if logged is None else _with_run_times(logged, recorded)
    return Recording(mcap, version, scene, _read_metrics(directory / METRICS_NAME), events,
                     first if first is not None else 0.0, last if last is not None else 0.0)


def _with_run_times(logged: tuple[dict, ...], recorded: list[dict]) -> tuple[dict, ...]:
    """The log's entries with ``run_s`` (s) from the recording's ``/events``, matched in order by kind and message
    (the recording holds the entries from its start on, in the log's order, plus its own last one)."""
    out, k = [], 0
    for entry in logged:
        for j in range(k, len(recorded)):
            if (recorded[j]["kind"], recorded[j]["message"]) == (entry.get("kind"), entry.get("message")):
                entry = {**entry, "run_s": recorded[j]["run_s"]}
                k = j + 1
                break
        out.append(entry)
    return tuple(out)


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        return 0


def _version(path: Path, metadata: dict[str, str]) -> int:
    try:
        version = int(metadata.get("format_version", ""))
    except ValueError:
        raise ViewpointError(f"{path}: format_version {metadata.get('format_version', '')[:20]!r} is not a "
                             "number") from None
    if version > FORMAT_VERSION:
        raise ViewpointError(f"{path}: recorded in format {version}, newer than this viewpoint reads "
                             f"({FORMAT_VERSION}); update viewpoint to open it")
    if version < 1:
        raise ViewpointError(f"{path}: format_version {version} is not a valid version")
    return version


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""


def _read_metrics(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return value if isinstance(value, dict) else None


def _read_events(path: Path) -> tuple[dict, ...] | None:
    """The event log's entries (a torn last line is skipped); None when there is no event log."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return None
    out = []
    for line in lines:
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(entry, dict):
            out.append(entry)
    return tuple(out)


def _messages(rec: Recording, topics: frozenset[str]) -> Iterator[tuple[str, Message]]:
    channels: dict[int, str] = {}
    for record in _records(rec.path):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            topic = channels.get(record.channel_id, "")
            if topic in topics:
                yield topic, record


def snapshots(rec: Recording) -> Iterator[Snapshot]:
    """One Snapshot per recorded control cycle, in time order (ViewpointError on a message that does not decode)."""
    maps: dict[int, np.ndarray] = {}
    plan: Plan | None = None
    pending: dict[int, PlanRecord] = {}
    for topic, message in _messages(rec, frozenset({"/cycle", "/map", "/plan", "/plan/fields"})):
        try:
            data = json.loads(message.data)
            if topic == "/map":
                occupied = fg.grid_cells(data)["occupied"].astype(bool)
                occupied.setflags(write=False)
                maps[message.sequence] = occupied
            elif topic == "/plan":
                pending[message.sequence] = codec.decode(data, PlanRecord)
            elif topic == "/plan/fields":
                record = pending.pop(message.sequence, None)
                if record is not None:
                    plan = _plan(record, fg.grid_cells(data))
            else:
                snap = data["snapshot"]
                version = codec.decode(snap["map_version"], int)
                yield codec.decode(snap, Snapshot, SNAPSHOT_ARRAYS, plan=plan, occupied=maps[version])
        except (ValueError, TypeError, KeyError) as exc:
            raise ViewpointError(f"{rec.path}: {topic} message at {message.log_time} ns does not decode "
                                 f"({type(exc).__name__}: {exc})") from None


def _plan(record: PlanRecord, cells: np.ndarray) -> Plan:
    def solved(role: str, name: str) -> SolvedObjective:
        return SolvedObjective(name, np.array(cells[f"{role}_labels"], dtype=np.int8),
                               np.array(cells[f"{role}_v"], dtype=np.float64))

    objectives = {o.role: solved(o.role, o.name) for o in record.objectives}
    if "dominant" not in objectives or set(objectives) - set(ROLES):
        raise ValueError("a plan needs a dominant objective and only the known roles")
    return Plan(record.stamp, record.target, record.ordering, objectives["dominant"], objectives.get("subordinate"),
                objectives.get("subordinate_within"), np.array(cells["kappa"], dtype=np.float64),
                cells["kappa_valid"].astype(bool), cells["visible"].astype(bool), cells["cspace"].astype(bool),
                dict(record.sweeps), record.converged)


def camera_frames(rec: Recording) -> Iterator[tuple[float, str, np.ndarray]]:
    """(run time s, camera name, BGR uint8 (H, W, 3)) for every recorded camera view, in time order; a view whose
    JPEG does not decode, or states more than ``app.recording.images.MAX_SIDE_PX`` a side, is skipped."""
    epoch = _epoch_ns(rec)
    for topic, message in _messages(rec, frozenset({"/camera/stationary", "/camera/mobile"})):
        try:
            jpeg = base64.b64decode(json.loads(message.data)["data"], validate=True)
        except (ValueError, KeyError, TypeError):
            continue
        image = decode_bounded(jpeg, cv2.IMREAD_COLOR)
        if image is not None:
            yield (message.log_time - epoch) / 1e9, topic.removeprefix("/camera/"), image


def camera_overlays(rec: Recording) -> Iterator[tuple[float, str, CameraOverlay]]:
    """(run time s, camera name, overlay) for every recorded view's overlays, at its view's time (a recording
    written before overlays were recorded has none); one that does not decode is skipped."""
    epoch = _epoch_ns(rec)
    for topic, message in _messages(rec, frozenset({"/camera/stationary/overlay", "/camera/mobile/overlay"})):
        try:
            overlay = codec.decode(json.loads(message.data), CameraOverlay)
            if overlay.score_map is not None:
                heat_levels(overlay.score_map)  # a map that does not decode is skipped here, not in the view
        except (ValueError, KeyError, TypeError):
            continue
        yield (message.log_time - epoch) / 1e9, topic.removeprefix("/camera/").removesuffix("/overlay"), overlay


def _epoch_ns(rec: Recording) -> int:
    for record in _records(rec.path):
        if isinstance(record, Metadata) and record.name == "viewpoint":
            return _int(record.metadata.get("epoch_ns", "0"))
    return 0
