"""Recording (app.recording): a headless run recorded and read back equal to the live one, every message valid
against its schema (Foxglove's well-known names for images and poses), a ``kill -9`` losing at most a second, the
size cap stopping with a message, and hostile inputs (unwritable places, NaN, huge values, bad caps)."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from app.headless import run_headless
from app.pipeline import Snapshot
from app.recording.messages import FORMAT_VERSION, all_schemas, heat_levels, heat_levels_png
from app.recording.reader import camera_frames, camera_overlays, open_recording, snapshots
from app.recording.run import NO_RECORD, RecordSpec, start_recorder
from app.setup import build_setup
from core.errors import ViewpointError
from core.messages import Bearing, Command, Pose2D, TargetEstimate, TargetState
from core.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 6.0


def _same(a: object, b: object) -> bool:
    """Equal, with NaN equal to NaN (a held decision's V is NaN): compared by exact repr of every float."""
    return repr(a) == repr(b)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A vision run of the paper room, recorded, with every live snapshot and plan kept."""
    directory = tmp_path_factory.mktemp("rec") / "run"
    live = []
    summary = run_headless(load_scene("paper_room"), duration=DURATION_S, progress=False, observations="vision",
                           record=RecordSpec(path=directory, camera_hz=2.0, grid_hz=4.0),
                           on_cycle=lambda pipeline, world: live.append(pipeline.snapshot))
    return directory, live, summary


def _records(path: Path) -> list:
    with path.open("rb") as f:
        return list(StreamReader(f).records)


def test_the_run_directory_holds_the_recording_the_events_the_metrics_and_the_scene(recorded) -> None:
    directory, _, summary = recorded
    assert {p.name for p in directory.iterdir()} == {"run.mcap", "events.jsonl", "metrics.json", "scene.toml"}
    assert json.loads((directory / "metrics.json").read_text()) == summary
    assert (directory / "scene.toml").read_text() == (ROOT / "static_scenes" / "paper_room.toml").read_text()
    rec = open_recording(directory)
    assert rec.format_version == FORMAT_VERSION and rec.metrics == summary and "paper_room" in rec.scene_text
    assert rec.start_s == 0.0 and rec.end_s == DURATION_S
    assert rec.events[0]["kind"] == "session" and "headless run of paper_room" in rec.events[0]["message"]


def test_snapshots_read_back_equal_the_live_ones(recorded) -> None:
    directory, live, _ = recorded
    back = list(snapshots(open_recording(directory / "run.mcap")))
    assert len(back) == len(live) == round(DURATION_S * 10) + 1
    recorded_fields = [f.name for f in dataclasses.fields(Snapshot) if f.name not in ("plan", "occupied")]
    assert {"pose", "estimate", "decision", "command", "robot_status", "health"} <= set(recorded_fields)
    for a, b in zip(live, back, strict=True):
        assert a.pose == b.pose and a.command == b.command and a.stamp == b.stamp
        for name in recorded_fields:  # every field, health and whatever is added later included
            assert _same(getattr(a, name), getattr(b, name)), name
        assert np.array_equal(a.occupied, b.occupied)
    plans = {b.plan.stamp: b.plan for b in back if b.plan is not None}
    assert len(plans) >= DURATION_S * 4 - 2, "a new plan every 0.25 s at 4 Hz"
    final, replayed = live[-1].plan, back[-1].plan
    assert replayed is not None and final is not None and replayed.stamp == final.stamp
    for name in ("kappa", "kappa_valid", "visible", "cspace"):
        assert np.array_equal(getattr(final, name), getattr(replayed, name), equal_nan=name == "kappa"), name
    for objective, again in zip(final.objectives, replayed.objectives, strict=True):
        assert objective.name == again.name
        assert np.array_equal(objective.v, again.v) and np.array_equal(objective.labels, again.labels)


def test_camera_views_come_back_as_bgr_images_at_the_rate_asked(recorded) -> None:
    directory, _, _ = recorded
    frames = list(camera_frames(open_recording(directory)))
    names = [name for _, name, _ in frames]
    assert names.count("stationary") == names.count("mobile") == DURATION_S * 2 + 1
    t, _, image = frames[0]
    assert t == 0.0 and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert [t for t, _, _ in frames] == sorted(t for t, _, _ in frames)


def test_each_camera_view_is_recorded_with_the_overlays_the_live_console_drew(recorded) -> None:
    directory, _, _ = recorded
    rec = open_recording(directory)
    views = {(t, name) for t, name, _ in camera_frames(rec)}
    overlays = {(t, name): o for t, name, o in camera_overlays(rec)}
    assert set(overlays) == views  # one overlay beside every view, at its time
    mobile = [o for (_, name), o in overlays.items() if name == "mobile"]
    stationary = [o for (_, name), o in overlays.items() if name == "stationary"]
    assert all(o.search is None and o.best is None and o.score_map is None for o in stationary)
    assert any(o.detection is not None for o in stationary)  # the person walks: the motion blob is found
    searched = [o for o in mobile if o.search is not None]
    assert searched and all(o.detection is None for o in mobile)
    for o in searched:
        assert o.best is not None and o.score_map is not None
        levels = heat_levels(o.score_map)  # the heat map's 256 levels, from the lowest score to the highest
        assert levels.ndim == 2 and levels.size > 1 and levels.min() == 0.0 and levels.max() in (0.0, 255.0)


def test_every_message_validates_against_its_schema_and_images_and_poses_are_foxglove_well_known(recorded) -> None:
    directory, _, _ = recorded
    with (directory / "run.mcap").open("rb") as f:
        reader = make_reader(f)  # the seeking reader: the file is finished, with its summary
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics["/camera/stationary"] == topics["/camera/mobile"] == "foxglove.CompressedImage"
        assert topics["/robot/pose"] == "foxglove.PoseInFrame" and topics["/tf"] == "foxglove.FrameTransform"
        assert topics["/plan/fields"] == topics["/map"] == "foxglove.Grid"
        assert topics["/scene"] == "foxglove.SceneUpdate" and topics["/events"] == "foxglove.Log"
        validators = {}
        seen: set[str] = set()
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if schema.name not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.name] = jsonschema.Draft202012Validator(doc)
            validators[schema.name].validate(json.loads(message.data))
            seen.add(channel.topic)
    assert seen == set(topics)


def test_a_schema_rejects_what_it_must() -> None:
    cycle = jsonschema.Draft202012Validator(all_schemas()["viewpoint.Cycle"])
    image = jsonschema.Draft202012Validator(all_schemas()["foxglove.CompressedImage"])
    assert not image.is_valid({"timestamp": {"sec": -1, "nsec": 0}, "frame_id": "x", "data": "", "format": "jpeg"})
    assert not image.is_valid({"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "x", "data": "", "format": "bmp"})
    assert not cycle.is_valid({"snapshot": {}, "plan_stamp": None, "stationary": None, "mobile": None,
                               "vision": None})


KILLED_CHILD = textwrap.dedent("""
    import sys
    from pathlib import Path
    from app.headless import run_headless
    from app.recording.run import RecordSpec
    from core.scene import load_scene

    def report(pipeline, world):
        print(pipeline.snapshot.stamp, flush=True)

    run_headless(load_scene("paper_room"), duration=3600.0, progress=False, observations="simulated",
                 record=RecordSpec(path=Path(sys.argv[1])), on_cycle=report)
""")


def test_kill_9_during_a_headless_run_loses_at_most_one_second(tmp_path: Path) -> None:
    directory = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", KILLED_CHILD, str(directory)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, cwd=tmp_path)
    assert proc.stdout is not None
    reached = 0.0
    for line in proc.stdout:  # the child prints each cycle's time once it is recorded
        reached = float(line)
        if reached >= 12.0:
            break
    os.kill(proc.pid, signal.SIGKILL)
    rest, _ = proc.communicate(timeout=30)
    reached = max([reached, *(float(x) for x in rest.split())])
    assert proc.returncode == -signal.SIGKILL and reached >= 12.0
    # The mcap library's own stream reader reads the cut file record by record up to the torn tail (no summary).
    channels, stamps = {}, []
    try:
        for record in StreamReader(io.BytesIO((directory / "run.mcap").read_bytes())).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message) and channels[record.channel_id] == "/cycle":
                stamps.append(json.loads(record.data)["snapshot"]["stamp"])
    except Exception as exc:  # the torn last record; everything before it was read
        assert type(exc).__name__ in ("EndOfFile", "error"), exc
    assert stamps and stamps == sorted(stamps) and stamps[-1] >= reached - 1.0, (stamps[-1], reached)
    rec = open_recording(directory)
    assert rec.metrics is None and rec.end_s == stamps[-1]
    assert sum(1 for _ in snapshots(rec)) == len(stamps)


def test_the_size_cap_stops_recording_says_so_and_leaves_a_finished_file(tmp_path, capsys) -> None:
    directory = tmp_path / "capped"
    summary = run_headless(load_scene("paper_room"), duration=6.0, progress=False, observations="vision",
                           record=RecordSpec(path=directory, max_mb=1.0, camera_hz=10.0))
    err = capsys.readouterr().err
    assert "viewpoint: recording stopped: size cap of 1 MB reached" in err
    size = (directory / "run.mcap").stat().st_size
    assert 0.5e6 < size <= 1e6
    with (directory / "run.mcap").open("rb") as f:
        assert make_reader(f).get_summary() is not None, "a capped file is finished, with its summary"
    rec = open_recording(directory)
    assert 0 < rec.end_s < 6.0 and rec.metrics == summary, "the run goes on, metrics written"
    assert any("recording stopped: size cap" in e["message"] for e in rec.events)


@pytest.mark.parametrize(("changes", "words"), [
    ({"max_mb": 0.0}, "--record-max-mb: must be a finite number in [1, 1e+06] MB, got 0"),
    ({"max_mb": -5.0}, "--record-max-mb: must be a finite number in"),
    ({"max_mb": math.nan}, "--record-max-mb: must be a finite number in [1, 1e+06] MB, got nan"),
    ({"max_mb": math.inf}, "got inf"),
    ({"max_mb": "10"}, "--record-max-mb: must be"),
    ({"camera_hz": -1.0}, "--record-camera-hz: must be a finite number in [0, 10] Hz"),
    ({"grid_hz": 0.0}, "--record-grid-hz: must be a finite number in [0.1, 10] Hz, got 0"),
    ({"grid_hz": 1e300}, "--record-grid-hz: must be"),
])
def test_bad_record_numbers_are_one_line(changes: dict, words: str) -> None:
    with pytest.raises(ViewpointError) as err:
        RecordSpec(**changes)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_an_unwritable_place_or_an_existing_recording_is_refused_before_the_run(tmp_path) -> None:
    blocker = tmp_path / "a file"
    blocker.write_text("")
    with pytest.raises(ViewpointError, match="cannot be written.*--no-record") as err:
        run_headless(load_scene("paper_room"), duration=1.0, record=RecordSpec(path=blocker / "run"))
    assert "\n" not in str(err.value)
    done = tmp_path / "done"
    run_headless(load_scene("paper_room"), duration=0.5, progress=False, record=RecordSpec(path=done))
    before = (done / "run.mcap").read_bytes()
    with pytest.raises(ViewpointError, match="already holds a recording"):
        run_headless(load_scene("paper_room"), duration=0.5, progress=False, record=RecordSpec(path=done))
    assert (done / "run.mcap").read_bytes() == before, "an earlier recording is never overwritten"


def test_no_record_makes_nothing(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    run_headless(load_scene("paper_room"), duration=0.5, progress=False, record=NO_RECORD)
    assert list(tmp_path.iterdir()) == []


def test_non_finite_and_huge_values_are_recorded_exactly_and_left_out_of_the_viewing_topics(tmp_path) -> None:
    scene = load_scene("paper_room")
    setup = build_setup(scene)
    stops: list[str] = []
    directory = tmp_path / "hostile"
    directory.mkdir()
    recorder = start_recorder(directory, setup, RecordSpec(path=directory), stops.append)
    base = _a_snapshot(scene)
    nan_pose = replace(base, stamp=0.1, pose=Pose2D(math.nan, math.inf, -math.inf),
                       estimate=TargetEstimate((math.nan, 1e308), 0.1, TargetState.SUSPECT, kappa=math.inf,
                                               covariance=((math.nan, 0.0), (0.0, -1.0))),
                       truth_subject=(1e308, -1e308), true_speed=math.nan, timings_ms={"sense": math.inf})
    huge = replace(base, stamp=0.2, pose=Pose2D(1e308, -1e308, 1e308), command=Command(0.0, 0.0, 1e308))
    bad = Bearing("mobile", (math.nan, 0.0), math.inf, 0.1, math.nan)
    for snap in (base, nan_pose, huge):
        recorder.cycle(snap, (bad, None))
    recorder.close()
    setup.close()
    assert stops == []
    back = list(snapshots(open_recording(directory)))
    for a, b in zip((base, nan_pose, huge), back, strict=True):
        for name in ("pose", "estimate", "command", "truth_subject", "true_speed", "timings_ms", "robot_status"):
            assert _same(getattr(a, name), getattr(b, name)), name
    poses = []
    with (directory / "run.mcap").open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            data = json.loads(message.data)  # strict JSON: no NaN anywhere
            jsonschema.validate(data, json.loads(schema.data))
            if channel.topic == "/robot/pose":
                poses.append(data["pose"]["position"]["x"])
    assert poses == [base.pose.x, 1e308], "the NaN pose is in /cycle only"


def _a_snapshot(scene):
    from drivers.robot import RobotStatus

    return Snapshot(stamp=0.0, pose=Pose2D(1.0, 2.0, 0.5), estimate=None, plan=None, decision=None,
                    command=Command(0.1, -0.2, 0.0), tracking=True, teleop=False, estop=None,
                    robot_status=RobotStatus(True, "ok", battery_v=24.5), settings=scene.planner,
                    occupied=scene.obstacle_mask(), map_version=0)


def test_a_newer_format_or_something_else_is_refused_in_one_line(tmp_path) -> None:
    from mcap.writer import Writer

    newer = tmp_path / "newer.mcap"
    with newer.open("wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("viewpoint", {"format_version": str(FORMAT_VERSION + 1)})
        w.finish()
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    for path, words in ((newer, f"recorded in format {FORMAT_VERSION + 1}, newer than this viewpoint reads"),
                        (junk, "not a"), (tmp_path / "nothing", "no recording there")):
        with pytest.raises(ViewpointError) as err:
            open_recording(path)
        assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_schemas_of_the_project_messages_are_valid_json_schemas() -> None:
    for name, doc in all_schemas().items():
        jsonschema.Draft202012Validator.check_schema(doc)
        assert doc["title"] == name


def test_the_cli_records_where_asked_and_not_at_all_with_no_record(tmp_path, monkeypatch, capsys) -> None:
    from app.cli import main

    monkeypatch.chdir(tmp_path)
    target = tmp_path / "cli-run"
    assert main(["headless", "--duration", "0.5", "--observations", "simulated", "--no-progress", "--json",
                 "--record", str(target), "--record-grid-hz", "2"]) == 0
    out = capsys.readouterr()
    assert f"viewpoint: recording to {target}" in out.err and json.loads(out.out)["cycles"] == 6
    assert open_recording(target).metrics == json.loads(out.out)
    assert main(["headless", "--duration", "0.5", "--observations", "simulated", "--no-progress", "--no-record"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli-run"], "nothing else made, no runs/"
    assert main(["headless", "--duration", "0.5", "--no-progress"]) == 0  # the default: runs/<UTC>-<scene>/
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.endswith("-paper_room") and (run / "run.mcap").is_file()


class FullDisk:
    """A file that takes ``room`` bytes and then fails every write as a full disk does (ENOSPC)."""

    def __init__(self, real, room: int) -> None:
        self.real, self.room = real, room

    def write(self, data: bytes) -> int:
        if self.real.tell() + len(data) > self.room:
            raise OSError(28, "No space left on device")
        return self.real.write(data)

    def __getattr__(self, name: str):
        return getattr(self.real, name)


def test_a_full_disk_stops_recording_with_a_message_and_the_run_goes_on(tmp_path, monkeypatch, capsys) -> None:
    real_open = Path.open

    def open_on_a_small_disk(self, mode="r", *args, **kwargs):
        handle = real_open(self, mode, *args, **kwargs)
        return FullDisk(handle, 60_000) if self.name == "run.mcap" else handle

    monkeypatch.setattr(Path, "open", open_on_a_small_disk)
    directory = tmp_path / "full"
    summary = run_headless(load_scene("paper_room"), duration=20.0, progress=False, record=RecordSpec(path=directory))
    monkeypatch.undo()
    assert summary["cycles"] == 201, "the run went on"
    assert "viewpoint: recording stopped: write failed: OSError: [Errno 28] No space left on device" in \
        capsys.readouterr().err
    events = [json.loads(line) for line in (directory / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "fault" and "No space left" in e["message"] for e in events)
    rec = open_recording(directory)  # what reached the disk reads, up to the last whole chunk
    assert 0 < rec.end_s < 20.0 and sum(1 for _ in snapshots(rec)) > 0


@pytest.mark.parametrize("command", ["headless", "console"])
def test_both_commands_take_the_recording_flags_with_their_bounds(command: str, capsys) -> None:
    from app.cli import build_parser

    args = build_parser().parse_args([command, "--record", "/tmp/x", "--record-max-mb", "5", "--record-camera-hz", "0",
                                      "--record-grid-hz", "0.5"])
    spec = RecordSpec.from_args(args)
    assert (spec.enabled, spec.path, spec.max_mb, spec.camera_hz, spec.grid_hz) == (True, Path("/tmp/x"), 5, 0, 0.5)
    assert not RecordSpec.from_args(build_parser().parse_args([command, "--no-record"])).enabled
    for flag, value in (("--record-max-mb", "-1"), ("--record-camera-hz", "nan"), ("--record-grid-hz", "1e9")):
        with pytest.raises(SystemExit):
            build_parser().parse_args([command, flag, value])
        err = capsys.readouterr().err
        assert f"argument {flag}: must be a finite number" in err and len(err.splitlines()) == 1


def test_event_log_entries_carry_the_run_time_they_were_recorded_at(tmp_path) -> None:
    directory = tmp_path / "timed"
    run_headless(load_scene("paper_room"), duration=3.0, progress=False, start_tracking_at=2.0,
                 record=RecordSpec(path=directory))
    events = open_recording(directory).events
    assert events[0]["run_s"] == 0.0 and "headless run" in events[0]["message"]
    (start,) = [e for e in events if e["kind"] == "mode" and e.get("after") == "tracking"]
    assert start["run_s"] == 2.0 and "t" in start, "the log's own fields are kept beside the run time"
    (directory / "events.jsonl").unlink()  # without the log, the recording's own copy
    copy = open_recording(directory).events
    assert [(e["kind"], e["run_s"]) for e in copy][:2] == [("session", 0.0), ("mode", 2.0)]
    assert copy[-1]["message"] == "recording ends: run ended"


def test_heat_levels_keep_the_heat_maps_256_levels_and_refuse_what_is_not_one() -> None:
    scores = np.array([[0.2, 0.4], [0.6, np.nan]], np.float32)  # NaN is drawn as 0, as the live view does
    levels = heat_levels(heat_levels_png(scores))
    assert levels.tolist() == [[85.0, 170.0], [255.0, 0.0]]
    assert heat_levels(heat_levels_png(np.full((3, 4), 0.7))).tolist() == [[0.0] * 4] * 3  # flat: all lowest
    for junk in ("", "not base64!", base64.b64encode(b"\x89PNG garbage").decode()):
        with pytest.raises(ValueError):
            heat_levels(junk)
