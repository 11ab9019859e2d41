"""A run's directory: where it goes, what it holds, and the recorder that fills it.

``runs/<UTC time>-<scene>/`` (or the directory ``--record PATH`` names) holds

* ``run.mcap``: the recording (``app.recording.messages`` lists its topics);
* ``events.jsonl``: the event log (``app.events``), the same entries as the recording's ``/events``;
* ``metrics.json``: the headless summary (headless runs only, written at the end);
* ``scene.toml``: the scene file as it was at the start (also attached to ``run.mcap``).

``RecordSpec`` is what the flags ask for; ``start_run`` makes the directory and the recorder, or raises a one-line
``ViewpointError`` naming the directory when it cannot be written.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.events import session_dir
from app.recording.messages import FORMAT_VERSION
from app.recording.recorder import Rates, Recorder
from app.recording.sink import McapSink
from app.setup import Setup
from core.errors import ViewpointError
from core.limits import CLI_LIMITS
from core.scene import Scene

MCAP_NAME = "run.mcap"
EVENTS_NAME = "events.jsonl"
METRICS_NAME = "metrics.json"
SCENE_NAME = "scene.toml"


@dataclass(frozen=True, slots=True)
class RecordSpec:
    """Whether and where to record, and how much.

    ``enabled`` False (``--no-record``) records nothing and makes no directory. ``path`` is the run directory
    (``--record PATH``, created; it must not hold a recording already); None puts it under ``root`` as
    ``<UTC time>-<scene>``. ``max_mb`` caps ``run.mcap`` (MB); ``camera_hz`` and ``grid_hz`` are the rates of the
    camera views (0: none) and of the plan grids. Each number is checked against ``core.limits.CLI_LIMITS``.
    """

    enabled: bool = True
    path: Path | None = None
    root: Path = field(default_factory=lambda: Path.cwd() / "runs")
    max_mb: float = 1024.0
    camera_hz: float = 1.0
    grid_hz: float = 1.0

    @classmethod
    def from_args(cls, args: Any) -> RecordSpec:
        """What ``--no-record``, ``--record PATH`` and the ``--record-*`` flags (``app.cli``) ask for."""
        return cls(enabled=not args.no_record, path=args.record, max_mb=args.record_max_mb,
                   camera_hz=args.record_camera_hz, grid_hz=args.record_grid_hz)

    def __post_init__(self) -> None:
        for key, value in (("record_max_mb", self.max_mb), ("record_camera_hz", self.camera_hz),
                           ("record_grid_hz", self.grid_hz)):
            problem = CLI_LIMITS[key].problem(value)
            if problem is not None:
                raise ViewpointError(f"--{key.replace('_', '-')}: {problem}")


#: What headless runs and tests that must not litter the repository pass.
NO_RECORD = RecordSpec(enabled=False)


def run_directory(spec: RecordSpec, scene_name: str, now: _dt.datetime | None = None) -> Path:
    """The run directory ``spec`` asks for, created (one ViewpointError line if it cannot be, or holds a run)."""
    directory = spec.path if spec.path is not None else session_dir(spec.root, scene_name, now)
    flag = f"--record {directory}" if spec.path is not None else f"run directory {directory}"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if (directory / MCAP_NAME).exists():
            raise ViewpointError(f"{flag}: already holds a recording ({MCAP_NAME}); choose a new directory")
        probe = directory / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ViewpointError(f"{flag}: cannot be written ({exc.strerror or type(exc).__name__}); "
                             "pass --no-record to run without recording") from None
    return directory


def scene_text(scene: Scene) -> str:
    """The scene file's text as it is now; for a scene built in code, its TOML."""
    if scene.source is not None:
        try:
            return Path(scene.source).read_text(encoding="utf-8")
        except OSError:
            pass
    from app.console.scenefile import scene_to_toml  # only for scenes without a readable file

    return scene_to_toml(scene, scene.obstacle_mask())


def start_recorder(directory: Path, setup: Setup, spec: RecordSpec, on_stop: Callable[[str], None],
                   info: dict[str, str] | None = None) -> Recorder:
    """Copy the scene into ``directory`` and open its ``run.mcap``; the recorder's run time 0 is now."""
    text = scene_text(setup.scene)
    try:
        (directory / SCENE_NAME).write_text(text, encoding="utf-8")
        metadata = {
            "format_version": str(FORMAT_VERSION),
            "scene": setup.scene.name,
            "epoch_ns": str(time.time_ns()),
            "robot": setup.options.robot.value if setup.world is not None else "rig",
            "observations": setup.observations.value,
            "seed": str(setup.options.seed),
            "camera_hz": repr(spec.camera_hz),
            "grid_hz": repr(spec.grid_hz),
            "max_mb": repr(spec.max_mb),
            **(info or {}),
        }
        sink = McapSink(directory / MCAP_NAME, int(spec.max_mb * 1e6), metadata, {SCENE_NAME: text.encode()},
                        on_stop)
    except OSError as exc:
        raise ViewpointError(f"--record {directory}: cannot be written ({exc.strerror or type(exc).__name__}); "
                             "pass --no-record to run without recording") from None
    return Recorder(sink, setup.scene, int(metadata["epoch_ns"]), Rates(spec.camera_hz, spec.grid_hz), setup.vision)


def write_metrics(directory: Path, summary: dict[str, Any]) -> None:
    """``metrics.json``, written to a temporary file and renamed (a reader never sees half a file)."""
    path = directory / METRICS_NAME
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def say_stopped(reason: str) -> None:
    """Headless: the one stderr line that tells the operator recording stopped."""
    print(f"viewpoint: recording stopped: {reason}", file=sys.stderr, flush=True)
