"""The console records too: the runtime hands every snapshot to a recorder thread (on the manual clock, no sleeps),
a scene load starts a new run directory that the event log follows, an early stop reaches every tab and the event
log, and ``--no-record`` keeps only the event log."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
from mcap.reader import make_reader
from support import wait_for

from app.clock import ManualClock
from app.console.session import Session
from app.pipeline import SetTracking
from app.recording.reader import open_recording, snapshots
from app.recording.recorder import ThreadedRecorder
from app.recording.run import RecordSpec, start_recorder
from app.runtime import Runtime
from app.setup import build_setup


def test_the_runtime_records_every_control_cycle_through_its_recorder_thread(scene, tmp_path) -> None:
    clock = ManualClock()
    directory = tmp_path / "run"
    directory.mkdir()
    stops: list[str] = []

    def recording(runtime: Runtime) -> ThreadedRecorder:
        recorder = start_recorder(directory, runtime.setup, RecordSpec(path=directory), stops.append)
        return ThreadedRecorder(recorder, clock=runtime.now)

    rt = Runtime(build_setup(scene), clock=clock, wait=clock.wait, recording=recording)
    rt.start()
    live = []
    try:
        clock.settle(threads=4)
        rt.submit(SetTracking(True))
        for _ in range(30):
            clock.advance(0.1)
            live.append(rt.snapshot)
    finally:
        rt.stop()
    assert stops == [] and rt.recorder is not None and rt.recorder.dropped == 0
    back = list(snapshots(open_recording(directory)))
    assert len(back) == 30 and [b.stamp for b in back] == sorted(b.stamp for b in back)
    by_stamp = {b.stamp: b for b in back}
    for a in live:
        b = by_stamp[a.stamp]
        assert a.pose == b.pose and a.command == b.command and repr(a.estimate) == repr(b.estimate)
        assert repr(a.decision) == repr(b.decision)
    assert any(b.tracking for b in back) and back[-1].plan is not None
    with (directory / "run.mcap").open("rb") as f:
        assert make_reader(f).get_summary() is not None, "stopping the runtime finishes the file"


@pytest.mark.wallclock  # a started session: its runtime's threads on the wall clock
def test_a_scene_load_starts_a_new_run_directory_that_the_event_log_follows(scene, tmp_path, make_setup) -> None:
    runs = tmp_path / "runs"
    session = Session(scene, make_setup, save_dir=tmp_path, runs_dir=runs)
    session.start()
    try:
        assert wait_for(lambda: session.snapshot is not None, 5.0)
        first = session.dir
        assert session.load_scene("l_room", "test").ok
        assert wait_for(lambda: session.snapshot is not None and session.snapshot.stamp > 0.3, 5.0)
    finally:
        session.stop()
    second = session.dir
    assert second != first and second.parent == first.parent == runs and second.name.endswith("-l_room")
    for directory, name in ((first, "paper_room"), (second, "l_room")):
        assert {"run.mcap", "events.jsonl", "scene.toml"} <= {p.name for p in directory.iterdir()}
        rec = open_recording(directory)
        assert f'name = "{name}"' in rec.scene_text and rec.end_s > 0.0
        assert next(snapshots(rec)).occupied.shape == (load_shape(name))
    first_log = [json.loads(line)["message"] for line in (first / "events.jsonl").read_text().splitlines()]
    second_log = [json.loads(line)["message"] for line in (second / "events.jsonl").read_text().splitlines()]
    assert any("the run continues in" in m for m in first_log)
    assert any("scene l_room loaded" in m for m in second_log) and second_log[-1] == "session closed"


def load_shape(name: str) -> tuple[int, int]:
    from core.scene import load_scene

    return load_scene(name).grid.shape


def test_an_early_stop_is_told_to_every_tab_and_logged(console) -> None:
    told: list[tuple[str, str]] = []
    client = SimpleNamespace(add_notification=lambda title, body, **kw: told.append((title, body)))
    console.panels[12345] = SimpleNamespace(client=client)
    try:
        recorder = console.session.runtime.recorder
        assert recorder is not None, "the console records by default"
        recorder.recorder.sink.stop("size cap of 1 MB reached")  # what the cap does when it is reached
        assert wait_for(lambda: told, 5.0)
    finally:
        del console.panels[12345]
    assert told == [("Recording stopped", "size cap of 1 MB reached; the run goes on unrecorded")]
    assert any(e["message"] == "recording stopped: size cap of 1 MB reached" for e in console.session.events.recent())


@pytest.mark.wallclock  # a started session: its runtime's threads on the wall clock
def test_no_record_keeps_the_event_log_and_nothing_else(scene, tmp_path, make_setup) -> None:
    session = Session(scene, make_setup, save_dir=tmp_path,
                      record=RecordSpec(enabled=False, root=tmp_path / "runs"))
    session.start()
    try:
        assert wait_for(lambda: session.snapshot is not None, 5.0)
    finally:
        session.stop()
    assert session.runtime.recorder is None
    assert [p.name for p in session.dir.iterdir()] == ["events.jsonl"]
