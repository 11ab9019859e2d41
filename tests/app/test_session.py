"""The console's session and its files: one robot per console, atomic saves, and the event log of a scripted session.

Shows: a busy port, an out-of-range port and an address of another machine are one-line errors within seconds
(in-process and through ``viewpoint console``), never a silent move to the next port or a hang; a save that fails
at any step leaves the previous file untouched and tells the operator; save names in any script load back; the
event log holds every operator action, mode change, E-STOP and reset, settings change (old -> new), refused input
and fault of a scripted session, one JSON object per line.
"""

from __future__ import annotations

import itertools
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import wait_for

from app.console import Console
from app.console.app import check_bindable
from app.console.session import Session
from app.pipeline import ChangeSettings, EditCells, SetTracking, Teleop
from core.errors import ViewpointError
from core.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


# ---- one robot, one console


@pytest.mark.wallclock  # a bound on real time, on real sockets
def test_a_busy_port_is_an_error_not_a_silent_move(scene, tmp_path, make_setup):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        t0 = time.monotonic()
        with pytest.raises(ViewpointError, match=f"--port {port}.*in use"):
            Console(scene, make_setup, port=port, save_dir=tmp_path, runs_dir=tmp_path)
        assert time.monotonic() - t0 < 3.0


@pytest.mark.wallclock  # a bound on real time, on real sockets
@pytest.mark.parametrize("host, port, message", [
    ("127.0.0.1", 99999, "must be in 0..65535"),
    ("127.0.0.1", -1, "must be in 0..65535"),
    ("10.99.99.99", 8080, "cannot bind"),  # an address of no interface here: bind fails at once, nothing is sent
])
def test_bad_host_or_port_fails_fast_with_one_line(host, port, message):
    t0 = time.monotonic()
    with pytest.raises(ViewpointError, match=message) as err:
        check_bindable(host, port)
    assert time.monotonic() - t0 < 4.0
    assert "\n" not in str(err.value)


def test_a_host_that_does_not_resolve_is_one_line(monkeypatch):
    """The resolver's answer is replayed, not asked for: a real lookup of a made-up name would send a DNS query off
    this machine, and tests send traffic to loopback only."""
    asked = []

    def no_such_host(host, *args, **kwargs):
        asked.append(host)
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_such_host)
    with pytest.raises(ViewpointError, match="cannot resolve") as err:
        check_bindable("no-such-host.invalid", 8080)
    assert asked == ["no-such-host.invalid"] and "\n" not in str(err.value)


@pytest.mark.wallclock  # a bound on real time, through a real process
@pytest.mark.parametrize("flags", [["--port", "99999"], ["--host", "10.99.99.99", "--port", "8080"],
                                   ["--allow-origin", "javascript:alert(1)"], ["--allow-origin", "https://a/b?c"],
                                   ["--allow-host", "evil..example"]])
def test_viewpoint_console_exits_2_within_seconds_on_a_bad_port_or_host(flags, tmp_path):
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "app.cli", "console", "--observations", "ideal", *flags],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert time.monotonic() - t0 < 30.0


def test_a_second_console_on_the_same_port_refuses(scene, tmp_path, make_setup):
    first = Console(scene, make_setup, port=0, save_dir=tmp_path, runs_dir=tmp_path)
    try:
        with pytest.raises(ViewpointError, match="in use"):
            Console(scene, make_setup, port=first.port, save_dir=tmp_path, runs_dir=tmp_path)
    finally:
        first.stop()


# ---- saves


class Notes:
    """Collects a tab's notifications."""

    def __init__(self) -> None:
        self.items: list[tuple] = []
        self.client_id = 7

    def add_notification(self, *args, **kwargs) -> None:
        self.items.append(args)


@pytest.fixture
def session(scene, tmp_path, make_setup):
    s = Session(scene, make_setup, save_dir=tmp_path / "scenes", runs_dir=tmp_path / "runs")
    s.start()
    assert wait_for(lambda: s.snapshot is not None, 3.0)
    yield s
    s.stop()


@pytest.mark.parametrize("step", ["write", "fsync", "replace"])
def test_a_failed_save_leaves_the_previous_file_untouched(session, monkeypatch, step):
    first = session.save_scene("lab", "test")
    assert first.ok
    good = first.path.read_bytes()
    session.submit(EditCells(((10, 14),), True), "test")
    assert wait_for(lambda: session.snapshot.occupied[14, 10], 2.0)

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    import app.console.scenefile as scenefile

    if step == "write":
        real_fdopen = os.fdopen

        class Truncating:
            def __init__(self, f):
                self.f = f

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.f.close()

            def write(self, text):
                self.f.write(text[: len(text) // 3])
                raise OSError(28, "No space left on device")

        monkeypatch.setattr(scenefile.os, "fdopen", lambda fd, *a, **k: Truncating(real_fdopen(fd, *a, **k)))
    else:
        monkeypatch.setattr(scenefile.os, step, disk_full)
    outcome = session.save_scene("lab", "test")
    assert not outcome.ok and "No space left" in outcome.message and "\n" not in outcome.message
    assert first.path.read_bytes() == good, "the previous good save is untouched"
    assert [p.name for p in first.path.parent.iterdir()] == ["lab.toml"], "no temporary file is left behind"
    assert any(e["kind"] == "refused" and "save refused" in e["message"] for e in session.events.recent())


@pytest.mark.parametrize("name", ["Küche", "実験室-2", "лаборатория_1", "café au lait", "😀 robot", "a'b\"c",
                                  "x" * 120])
def test_save_names_in_any_script_load_back(session, name):
    outcome = session.save_scene(name, "test")
    assert outcome.ok, outcome.message
    loaded = load_scene(outcome.path)
    assert loaded.name == name
    assert np.array_equal(loaded.obstacle_mask(), session.snapshot.occupied)


@pytest.mark.parametrize("name", ["../evil", "a/b", ".hidden", "", "nul\x00l", "tab\tname", "x" * 121, "é" * 101,
                                  "\ud800"])
def test_unsafe_save_names_are_refused_with_one_line(session, name):
    outcome = session.save_scene(name, "test")
    assert not outcome.ok and "\n" not in outcome.message
    assert not any(session.save_dir.glob("*")) if session.save_dir.exists() else True


def test_console_save_notifies_the_tab(console):
    tab = Notes()
    assert console.save_scene(tab, "noted") is not None and tab.items[-1][0] == "Scene saved"
    assert console.save_scene(tab, "../noted") is None and tab.items[-1][0] == "Not saved"


# ---- the event log


def test_the_event_log_of_a_scripted_session(session):
    session.submit(SetTracking(True), "tab 1")
    session.submit(ChangeSettings((("c", 0.3),)), "tab 1")
    session.submit(ChangeSettings((("c", float("nan")),)), "tab 2")
    assert wait_for(lambda: session.snapshot.tracking and session.snapshot.settings.c == 0.3, 2.0)
    session.estop("tab 2")
    assert wait_for(lambda: session.snapshot.estopped and not session.snapshot.tracking, 2.0)
    session.submit(SetTracking(True), "tab 1")  # refused while E-stopped
    session.reset_estop("tab 1")
    assert wait_for(lambda: not session.snapshot.estopped, 2.0)
    session.teleop(0.2, 0.0)
    assert wait_for(lambda: session.snapshot.teleop, 2.0)
    session.teleop(0.0, 0.0)
    session.submit(EditCells(((10, 14),), True), "tab 1")
    session.save_scene("scripted", "tab 1")
    session.refused("tab 3", "foreign Origin 'http://evil.example'")
    assert wait_for(lambda: session.snapshot.occupied[14, 10], 2.0)
    time.sleep(0.3)
    session.stop()
    lines = session.events.path.read_text(encoding="utf-8").splitlines()
    entries = [json.loads(line) for line in lines]  # one JSON object per line
    assert session.events.path.parent.parent == session.dir.parent and session.dir.name.endswith("-paper_room")
    kinds = [e["kind"] for e in entries]
    for kind in ("session", "operator", "mode", "estop", "reset", "settings", "refused"):
        assert kind in kinds, kind
    assert all({"t", "mono", "kind", "message"} <= set(e) for e in entries)
    assert [e["mono"] for e in entries] == sorted(e["mono"] for e in entries)
    settings = next(e for e in entries if e["kind"] == "settings")
    assert (settings["key"], settings["old"], settings["new"]) == ("c", 0.6, 0.3)
    messages = " | ".join(e["message"] for e in entries)
    assert "idle -> tracking" in messages and "tracking -> idle: E-STOP" in messages
    assert "start tracking refused: E-STOP is engaged" in messages
    assert "c: must be" in messages and "nan" in messages
    assert "-> teleop" in messages and "foreign Origin" in messages and "scene saved" in messages
    assert entries[-1]["message"] == "session closed"


def test_an_unwritable_event_log_keeps_entries_in_memory(tmp_path):
    from app.events import EventKind, EventLog

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    log = EventLog(blocker / "events.jsonl")
    log.record(EventKind.OPERATOR, "still kept")
    recent = log.recent()
    assert recent[-1]["message"] == "still kept" and recent[0]["kind"] == "fault"


def test_estop_during_load_holds_in_the_new_runtime_without_a_browser(session):
    session.submit(SetTracking(True), "tab 1")
    old = session.runtime
    stop = old.stop

    def stop_and_press() -> None:
        session.estop("tab 9")
        stop()

    old.stop = stop_and_press  # type: ignore[method-assign]
    assert session.load_scene("two_rooms", "tab 1").ok
    new = session.runtime
    assert wait_for(lambda: new.snapshot is not None, 3.0)
    assert new.snapshot.estopped and new.snapshot.command.v == 0.0 and not new.snapshot.tracking
    assert new.snapshot.estop.source == "tab 9"


def test_teleop_refuses_non_finite_and_out_of_limit_speeds(session):
    for v, w in ((float("nan"), 0.0), (0.0, float("inf")), (50.0, 0.0), (0.0, -40.0)):
        session.runtime.submit(Teleop(v, w))
    time.sleep(0.4)
    snap = session.snapshot
    assert not snap.teleop and snap.command.v == 0.0
    assert sum("teleop refused" in e["message"] for e in session.events.recent()) == 4


# ---- edits that cross the person's walk, and undo


def test_an_edit_across_the_walk_saves_with_the_walk_rerouted(session):
    from app.console.walk import leg_blocked

    scene = session.scene
    walk = scene.subject.waypoints
    # Wall off the middle of the walk's first leg (the running world accepts any edit).
    a, b = walk[0], walk[1]
    mid = scene.grid.world_to_cell(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2))
    wall = tuple((mid[0] + dx, mid[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                 if scene.grid.contains_cell(mid[0] + dx, mid[1] + dy))
    session.submit(EditCells(wall, True), "test")
    assert wait_for(lambda: session.snapshot.occupied[mid[1], mid[0]], 2.0)
    outcome = session.save_scene("walled", "test")
    assert outcome.ok and outcome.warning and "re-routed" in outcome.message
    loaded = load_scene(outcome.path)
    occupied = loaded.obstacle_mask()
    assert np.array_equal(occupied, session.snapshot.occupied)
    legs = list(itertools.pairwise(loaded.subject.waypoints))
    assert not any(leg_blocked(loaded.grid, occupied, p, q) for p, q in legs)
    for original, saved in ((walk[0], loaded.subject.waypoints[0]), (walk[-1], loaded.subject.waypoints[-1])):
        ix, iy = loaded.grid.world_to_cell(original)
        # A waypoint stays where it was unless the edit walled it in; then it moves to the nearest free cell.
        assert saved == original if not occupied[iy, ix] else not occupied[loaded.grid.world_to_cell(saved)[::-1]]


def test_undo_flips_back_only_what_the_edit_changed(console):
    from app.benchmarks.console import WireClient

    wc = WireClient(console.port)
    try:
        assert wc.connected.wait(10.0) and wait_for(lambda: len(console.panels) == 1, 5.0)
        panel = next(iter(console.panels.values()))
        snap = console.session.snapshot
        before = snap.occupied.copy()
        occupied_cell = tuple(int(v) for v in np.argwhere(before)[0][::-1])  # (ix, iy) of an obstacle cell
        free_cell = tuple(int(v) for v in np.argwhere(~before)[0][::-1])
        console._edit(panel, (occupied_cell, free_cell), True, snap)  # only the free cell changes
        assert wait_for(lambda: console.session.snapshot.occupied[free_cell[1], free_cell[0]], 2.0)
        assert panel.undo[-1].cells == (free_cell,)
        console.undo_edit(panel)
        assert wait_for(lambda: np.array_equal(console.session.snapshot.occupied, before), 2.0)
        assert not panel.undo
    finally:
        wc.close()
