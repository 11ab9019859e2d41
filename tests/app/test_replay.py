"""``viewpoint replay``: the replay clock, the snapshot source and the read-only console, without a browser.

Shows: played on a manual clock the source yields the live run's snapshots, pose for pose, in order; play, pause,
seek and speed move the position exactly as asked and never out of the recording (any sequence, hypothesis);
hostile speeds and seek positions are one-line errors that change nothing; the replay console has no control that
acts on a robot, refuses foreign origins and crafted slider values, and a seek through the slider rewinds the
trails and plots.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import wait_for

from app.benchmarks.console import WireClient
from app.clock import ManualClock
from app.console import Console
from app.console.layers import draw_camera_view
from app.console.replay import (
    CAMERA_LABELS,
    SPEEDS,
    CameraTrack,
    RecordedEvent,
    ReplayClock,
    ReplayControls,
    ReplaySource,
    Timeline,
    recorded_events,
    source_from_recording,
    speed_label,
)
from app.headless import run_headless
from app.recording.messages import CameraOverlay, heat_levels
from app.recording.reader import camera_frames, camera_overlays, open_recording
from app.recording.run import RecordSpec
from core.errors import ViewpointError
from core.scene import load_scene

#: Labels of controls that would act on a robot or its map: none may exist in a replay.
ROBOT_CONTROLS = {"E-STOP", "Start tracking", "Stop tracking", "Reset E-STOP", "Ordering", "Gain c (m/s)",
                  "Precision goals N", "Clearance (m)", "Visibility margin (m)", "Click tool", "Save as",
                  "Undo last edit", "Save scene file", "Scene", "…or path", "Load scene", "Forward", "Turn left",
                  "Turn right", "Back", "Token", "Unlock controls"}


@pytest.fixture(scope="module")
def live():
    """A 12 s headless run (simulated bearings): its scene, every control cycle's snapshot and the world's pose."""
    scene = load_scene("paper_room")
    snaps, poses = [], []

    def cycle(pipeline, world):
        snaps.append(pipeline.snapshot)
        poses.append((world.pose.x, world.pose.y, world.pose.yaw))

    run_headless(scene, duration=12.0, seed=3, progress=False, on_cycle=cycle, observations="simulated")
    return scene, tuple(snaps), poses


def test_played_on_a_manual_clock_the_replay_yields_the_live_snapshots_pose_for_pose(live):
    scene, snaps, _ = live
    clock = ManualClock()
    source = ReplaySource(scene, snaps, now=clock)
    assert source.snapshot is snaps[0]  # paused at the start before Play
    source.clock.play()
    for snap in snaps:
        # 1 µs past each recorded stamp (the clock's sums round; the stamps are the recording's own).
        clock.advance(snap.stamp - snaps[0].stamp + 1e-6 - clock())
        shown = source.snapshot
        assert shown is snap
        assert shown.pose == snap.pose and shown.estimate == snap.estimate
    clock.advance(1.0)
    assert source.snapshot is snaps[-1] and not source.clock.playing


def test_seeking_to_every_recorded_stamp_gives_that_cycles_pose(live):
    scene, snaps, poses = live
    source = ReplaySource(scene, reversed(snaps), now=ManualClock())  # any order in: sorted by stamp
    for snap, pose in zip(snaps, poses, strict=True):
        source.clock.seek(snap.stamp)
        got = source.snapshot
        assert got is snap
        assert (got.pose.x, got.pose.y, got.pose.yaw) == pose  # the world's pose in that cycle, exactly


def test_recorded_overlays_off_their_views_are_left_out_and_the_notes_say_so(live):
    scene, snaps, _ = live
    view = np.zeros((360, 1440, 3), np.uint8)
    frames = [(0.0, "cam", view), (1.0, "cam", view), (1.0, "other", view)]
    off = CameraOverlay((-5, -5, 10, 10), (0, 0, 10**6, 10**5), None, None)
    source = ReplaySource(scene, snaps, frames=frames, now=ManualClock(),
                          overlays={(0.0, "cam"): off, (1.0, "cam"): CameraOverlay(None, None, (10, 10, 5, 5), None),
                                    (1.0, "other"): off})
    assert source.cameras["cam"].unfit_overlays == 1 and source.cameras["other"].unfit_overlays == 1
    assert any(note.startswith("2 recorded camera overlays") for note in source.notes)
    assert not any("overlays" in note for note in ReplaySource(scene, snaps, frames=frames[:1]).notes)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A recorded 6 s vision run (camera views at 2 Hz) with every live snapshot kept."""
    directory = tmp_path_factory.mktemp("rec") / "run"
    live = []
    run_headless(load_scene("paper_room"), duration=6.0, progress=False, observations="vision",
                 record=RecordSpec(path=directory, camera_hz=2.0),
                 on_cycle=lambda pipeline, world: live.append(pipeline.snapshot))
    return directory, tuple(live)


def test_a_recorded_run_replays_with_the_live_runs_poses_exactly(recorded):
    directory, live = recorded
    source = source_from_recording(open_recording(directory), now=ManualClock())
    replayed = source.timeline.snapshots
    assert len(replayed) == len(live)
    for got, want in zip(replayed, live, strict=True):
        assert got.stamp == want.stamp
        assert repr(got.pose) == repr(want.pose)  # exactly: every float's repr
        assert repr(got.estimate) == repr(want.estimate) and got.command == want.command
    # Played on the replay clock, each moment shows the pose the live run had then.
    source.clock.play()
    clock = source.clock._now
    for want in live[::7]:
        clock.advance(want.stamp - source.clock.position() + 1e-6)
        assert source.snapshot.pose == want.pose
    # The camera views come back under the live console's labels, and show at their time.
    assert set(source.cameras) == {CAMERA_LABELS["stationary"], CAMERA_LABELS["mobile"]}
    images = source.camera_images(480)
    assert images is not None and all(im.shape[1] == 480 and im.dtype == np.uint8 for im in images.values())


def test_replayed_camera_views_carry_the_recorded_overlays(recorded):
    directory, _ = recorded
    rec = open_recording(directory)
    source = source_from_recording(rec, now=ManualClock())
    overlays = {(t, name): o for t, name, o in camera_overlays(rec)}
    searched = [(t, bgr) for t, name, bgr in camera_frames(rec)
                if name == "mobile" and overlays[(t, name)].search is not None]
    assert searched, "the robot camera searched at least once in the recorded run"
    t, bgr = searched[-1]
    o = overlays[(t, "mobile")]
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    want = draw_camera_view(rgb, search=o.search, best=o.best, score_map=heat_levels(o.score_map),
                            width=480)
    source.clock.seek(t)
    got = source.camera_images(480)[CAMERA_LABELS["mobile"]]
    assert np.array_equal(got, want)  # as the live console drew it: boxes and heat map
    assert not np.array_equal(got, draw_camera_view(rgb, width=480))  # and not the bare panorama


def test_a_recording_older_than_replay_reads_is_refused_in_one_line(recorded):
    directory, _ = recorded
    rec = open_recording(directory)
    with pytest.raises(ViewpointError, match="older than the oldest this viewpoint replays") as info:
        source_from_recording(replace(rec, format_version=0))
    assert "\n" not in str(info.value)
    with pytest.raises(ViewpointError, match="holds no scene"):
        source_from_recording(replace(rec, scene_text="  "))


def test_events_are_placed_by_their_run_time_or_shown_from_the_start():
    entries = [{"t": "a", "run_s": 4.0}, {"t": "b"}, {"t": "c", "run_s": math.nan}, {"t": "d", "run_s": True},
               {"t": "e", "run_s": "5"}]
    assert [e.t for e in recorded_events(entries, 1.5)] == [4.0, 1.5, 1.5, 1.5, 1.5]


def test_play_pause_seek_and_speed_on_a_manual_clock():
    clock = ManualClock(100.0)
    replay = ReplayClock(10.0, 40.0, now=clock)
    assert replay.position() == 10.0 and not replay.playing
    clock.advance(5.0)
    assert replay.position() == 10.0  # paused: time passing moves nothing
    replay.play()
    clock.advance(2.0)
    assert replay.position() == pytest.approx(12.0)
    replay.set_speed(4.0)
    clock.advance(1.0)
    assert replay.position() == pytest.approx(16.0)
    replay.pause()
    clock.advance(3.0)
    assert replay.position() == pytest.approx(16.0)
    assert replay.seek(25.5) == 25.5 and replay.position() == 25.5
    replay.set_speed(0.25)
    replay.play()
    clock.advance(2.0)
    assert replay.position() == pytest.approx(26.0)
    replay.set_speed(8.0)
    clock.advance(100.0)
    assert replay.position() == 40.0 and not replay.playing  # stops at the end
    replay.play()  # from the end: again from the start
    assert replay.position() == 10.0
    assert replay.seek(-1e300) == 10.0 and replay.seek(1e300) == 40.0


@pytest.mark.parametrize("speed", [0.0, 0.24, 8.01, -1.0, math.nan, math.inf, "2", True, None, 1e300])
def test_a_speed_outside_the_limits_is_refused_and_changes_nothing(speed):
    replay = ReplayClock(0.0, 10.0, now=ManualClock())
    replay.set_speed(2.0)
    with pytest.raises(ViewpointError, match="speed") as info:
        replay.set_speed(speed)
    assert "\n" not in str(info.value) and replay.speed == 2.0


@pytest.mark.parametrize("position", [math.nan, math.inf, -math.inf, "soon", "3", True, None, [1.0]])
def test_a_non_finite_or_non_number_seek_is_refused_and_changes_nothing(position):
    replay = ReplayClock(0.0, 10.0, now=ManualClock())
    replay.seek(4.0)
    with pytest.raises(ViewpointError, match="seek") as info:
        replay.seek(position)
    assert "\n" not in str(info.value) and replay.position() == 4.0


@pytest.mark.parametrize("span", [(0.0, math.nan), (math.inf, 1.0), (5.0, 4.0)])
def test_a_recording_without_a_finite_span_is_refused(span):
    with pytest.raises(ViewpointError, match="span"):
        ReplayClock(*span, now=ManualClock())


_OPS = st.one_of(
    st.tuples(st.just("advance"), st.floats(0.0, 50.0)),
    st.tuples(st.just("seek"), st.floats(-100.0, 100.0)),
    st.tuples(st.just("speed"), st.sampled_from(SPEEDS)),
    st.tuples(st.just("play"), st.none()),
    st.tuples(st.just("pause"), st.none()),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(_OPS, max_size=30), st.floats(-1e3, 1e3), st.floats(0.0, 1e3))
def test_any_sequence_keeps_the_position_inside_the_recording_and_moving_by_speed_times_time(ops, start, length):
    clock = ManualClock()
    replay = ReplayClock(start, start + length, now=clock)
    for op, arg in ops:
        before, playing, speed = replay.position(), replay.playing, replay.speed
        if op == "advance":
            clock.advance(arg)
            expected = min(start + length, before + arg * speed) if playing else before
            assert replay.position() == pytest.approx(expected, rel=1e-9, abs=1e-6)
        elif op == "seek":
            assert replay.seek(arg) == min(start + length, max(start, arg))
        elif op == "speed":
            replay.set_speed(arg)
            assert replay.position() == pytest.approx(before, abs=1e-9)
        elif op == "play":
            replay.play()
        else:
            replay.pause()
            assert replay.position() == pytest.approx(before, abs=1e-9)
        assert start <= replay.position() <= start + length


def test_timeline_finds_the_last_snapshot_at_or_before_a_time(live):
    _, snaps, _ = live
    timeline = Timeline(snaps)
    assert timeline.at(snaps[0].stamp - 1.0) is None
    assert timeline.at(snaps[5].stamp) is snaps[5]
    assert timeline.at((snaps[5].stamp + snaps[6].stamp) / 2) is snaps[5]
    assert timeline.before(snaps[5].stamp, 3) == snaps[3:6]
    assert timeline.before(snaps[0].stamp - 1.0, 3) == ()
    with pytest.raises(ViewpointError, match="no control cycle"):
        Timeline([])


def test_camera_track_keeps_each_view_small_and_picks_the_frame_of_the_time():
    track = CameraTrack(width=120)
    frames = [np.full((90, 360, 3), i * 40, np.uint8) for i in range(3)]
    frames[1][..., 0] = 255  # blue in BGR
    for t, frame in zip((2.0, 0.0, 1.0), (frames[2], frames[0], frames[1]), strict=True):
        track.add(t, frame)
    assert track.at(-0.1) is None
    assert track.at(0.5).shape == (30, 120, 3)
    assert int(track.at(1.2)[0, 0, 2]) == 255  # stored RGB: the blue channel last
    assert int(track.at(9.0)[0, 0, 0]) == 80
    for bad in (np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32), np.zeros((0, 10, 3), np.uint8)):
        with pytest.raises(ViewpointError, match="BGR"):
            track.add(3.0, bad)


def test_source_shows_cameras_and_events_as_they_were_at_the_position(live):
    scene, snaps, _ = live
    t0 = snaps[0].stamp
    frames = [(t0 + 1.0, "robot camera", np.zeros((60, 240, 3), np.uint8)),
              (t0 + 3.0, "robot camera", np.full((60, 240, 3), 200, np.uint8))]
    events = [RecordedEvent(t0 + 2.0, {"t": "2026-01-01T00:00:02", "kind": "operator", "message": "b"}),
              RecordedEvent(t0 + 0.5, {"t": "2026-01-01T00:00:01", "kind": "operator", "message": "a"})]
    source = ReplaySource(scene, snaps, frames, events, now=ManualClock())
    assert source.camera_images(480) == {}
    assert source.events.recent(5) == []
    source.clock.seek(t0 + 2.5)
    images = source.camera_images(480)
    assert images is not None and images["robot camera"].shape == (120, 480, 3) and images["robot camera"].max() == 0
    assert [e["message"] for e in source.events.recent(5)] == ["a", "b"]
    assert [e["message"] for e in source.events.recent(1)] == ["b"]
    assert ReplaySource(scene, snaps, now=ManualClock()).camera_images(480) is None  # no cameras recorded


# ---- the replay console


@pytest.fixture
def replay_console(live):
    scene, snaps, _ = live
    source = ReplaySource(scene, snaps, name="test run")
    console = Console(scene, None, port=0, source=source)
    controls = ReplayControls(console, source)
    console.on_tick = controls.sync
    console.start()
    yield console, source, controls
    console.stop()


def _labels(gui) -> set[str]:
    return {h.label for h in gui._gui_input_handle_from_uuid.values()}


def test_the_replay_console_has_no_control_that_acts_on_a_robot(replay_console):
    console = replay_console[0]
    wc = WireClient(console.port)
    try:
        assert wc.connected.wait(10.0) and not wc.error
        assert wait_for(lambda: len(console.panels) == 1, 5.0)
        panel = next(iter(console.panels.values()))
        shown = _labels(console.server.gui) | _labels(panel.client.gui)
        assert shown & ROBOT_CONTROLS == set()
        assert {"Play", "Pause", "Time (s)", "Speed", "Ground field", "Goal sets"} <= shown
        with pytest.raises(RuntimeError, match="no live session"):
            _ = console.session
        assert wait_for(lambda: "Replay of test run" in console.status.content, 5.0)
    finally:
        wc.close()


def _gui_update(handle, value) -> dict:
    return {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}


def test_the_slider_seeks_and_rewinds_and_hostile_values_change_nothing(replay_console, live):
    console, source, controls = replay_console
    _, snaps, _ = live
    wc = WireClient(console.port)
    try:
        assert wc.connected.wait(10.0) and not wc.error
        assert wait_for(lambda: len(console.panels) == 1, 5.0)
        wc.send(_gui_update(controls.position, 8.0))
        assert wait_for(lambda: abs(source.clock.position() - (snaps[0].stamp + 8.0)) < 1e-9, 5.0)
        # The trails hold the path up to 8 s, as if it had been watched live.
        assert wait_for(lambda: len(console.trails["robot"].points) > 5, 5.0)
        assert len(console.history.t) > 5
        for hostile in (math.nan, 1e9, -5.0, "3", None, True):
            wc.send(_gui_update(controls.position, hostile))
        wc.send(_gui_update(controls.speed, "100×"))
        wc.send(_gui_update(controls.speed, speed_label(4.0)))
        assert wait_for(lambda: source.clock.speed == 4.0, 5.0)
        assert source.clock.position() == pytest.approx(snaps[0].stamp + 8.0)
    finally:
        wc.close()


def test_a_speed_set_outside_the_panel_shows_in_it(replay_console):
    console, source, controls = replay_console
    console.queue(lambda: source.clock.set_speed(4.0))  # as --speed does, on the updater thread
    assert wait_for(lambda: controls.speed.value == speed_label(4.0), 5.0)
    console.queue(lambda: source.clock.set_speed(3.0))  # not offered: the dropdown stays, the readout says it
    assert wait_for(lambda: "3×" in controls.readout.content, 5.0)
    assert controls.speed.value == speed_label(4.0) and source.clock.speed == 3.0


def test_the_replay_console_refuses_foreign_origins(replay_console):
    console, _, _ = replay_console
    wc = WireClient(console.port, origin="http://evil.example")
    try:
        assert wc.connected.wait(10.0)
        assert "403" in wc.error
        assert console.panels == {}
    finally:
        wc.close()


def test_the_estimate_trail_keeps_only_ok_estimates(replay_console):
    """Issue 10: "the trails drop rejected fixes". Every other cycle's estimate is made a far-off SUSPECT, PREDICTED
    or LOST one (a rejected or coasting fix); a rewind over them, the live path's drawing of each cycle, keeps the
    OK positions alone."""
    from core.messages import TargetState

    console, source, _ = replay_console
    snaps = source.timeline.snapshots
    states = [TargetState.SUSPECT, TargetState.PREDICTED, TargetState.LOST]
    mixed, wild = [], set()
    for i, snap in enumerate(snaps):
        if snap.estimate is None or snap.estimate.position is None:
            mixed.append(snap)
        elif i % 2:
            far = (snap.estimate.position[0] + 40.0 + i, snap.estimate.position[1] - 40.0)
            wild.add(far)
            mixed.append(replace(snap, estimate=replace(snap.estimate, state=states[i % 3], position=far)))
        else:
            mixed.append(replace(snap, estimate=replace(snap.estimate, state=TargetState.OK)))
    assert wild, "the run had estimates to corrupt"
    console.rewind(mixed)
    trail = {tuple(p) for p in console.trails["estimate"].array().tolist()}
    assert trail and not trail & wild
    ok = {s.estimate.position for s in mixed if s.estimate is not None and s.estimate.ok}
    assert trail <= ok
