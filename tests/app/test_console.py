"""The console without a browser: viser in-process on a free port, browserless wire clients, and its pure parts.

Shows: the share-URL tunnel is refused server side (a crafted request opens nothing); loopback by default; off
loopback a tab without the token is read-only (its crafted control messages are refused) while E-STOP works for it;
callbacks only queue and the runtime applies them; floor clicks edit the map and the plan follows; a saved scene
loads back to the same map; a bad scene file changes nothing; a stalled console or a vanished client never stops
the control loop; the ground layers, meshes and camera overlays are what the operator is told they are.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import viser._viser
from hypothesis import given, settings
from hypothesis import strategies as st
from support import wait_for

from app.benchmarks.console import WireClient
from app.console import Console
from app.console.layers import (
    CSPACE,
    EDITED,
    FLOOR,
    GOAL_FINAL,
    Field,
    GroundPainter,
    History,
    LayerConfig,
    Trail,
    draw_camera_view,
    field_values,
    obstacle_mesh,
    pixels_per_cell,
    ray_to_ground,
    rectangle_cells,
)
from app.console.panel import ORDERING_LABELS, ordering_label
from app.console.scenefile import edits, save_path, scene_to_toml
from app.console.security import Access, is_loopback
from app.console.status import status_html
from app.pipeline import EditCells, SetTracking
from core.errors import SceneError
from core.planner import Planner
from core.scene import Ordering, load_scene, parse_scene


@pytest.fixture
def client(console):
    """A connected wire client and its panel."""
    wc = WireClient(console.port)
    assert wc.connected.wait(10.0) and not wc.error
    assert wait_for(lambda: len(console.panels) == 1, 5.0)
    yield wc, next(iter(console.panels.values()))
    wc.close()


def gui_update(handle, value) -> dict:
    return {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}


def click_message(point: tuple[float, float]) -> dict:
    """A floor click straight down onto world point (m), as the browser sends it."""
    return {
        "type": "ScenePointerMessage", "event_type": "click", "ray_origin": (float(point[0]), float(point[1]), 5.0),
        "ray_direction": (0.0, 0.0, -1.0), "screen_pos": ((0.5, 0.5),), "modifier": None,
    }


# ---- security


def test_binds_loopback_by_default_and_reports_the_real_port(console):
    assert console.server._websock_server._host == "127.0.0.1"
    assert console.port > 0 and console.url == f"http://127.0.0.1:{console.port}"
    assert not console.access.required and console.access.token is None


@pytest.mark.parametrize("host, loop", [("127.0.0.1", True), ("localhost", True), ("::1", True), ("127.1.2.3", True),
                                        ("0.0.0.0", False), ("192.168.1.5", False), ("::", False),
                                        ("robot.lab", False)])
def test_is_loopback(host, loop):
    assert is_loopback(host) is loop


def test_token_is_required_off_loopback_and_checked():
    access = Access("0.0.0.0")
    assert access.required and len(access.token) >= 12
    assert not access.allowed(3)
    assert not access.unlock(3, "wrong")
    assert access.unlock(3, f" {access.token} ") and access.allowed(3) and not access.allowed(4)
    access.forget(3)
    assert not access.allowed(3)


def test_a_crafted_share_request_opens_no_tunnel(console, client, monkeypatch):
    created: list[object] = []
    monkeypatch.setattr(viser._viser, "ViserTunnel", lambda *a, **k: created.append(a))
    wc, _ = client
    threads_before = {t.ident for t in threading.enumerate()}
    refused = console.gate.refused_share_requests
    wc.send({"type": "ShareUrlRequest"})
    assert wait_for(lambda: console.gate.refused_share_requests == refused + 1, 3.0)
    time.sleep(0.5)  # viser's own handler would have submitted request_share_url to its pool by now
    assert created == []
    assert console.server._share_tunnel is None
    new = [t for t in threading.enumerate() if t.ident not in threads_before]
    assert not [t for t in new if "tunnel" in t.name.lower() or "share" in t.name.lower()]
    # The server-side API is neutralised as well.
    assert console.server.request_share_url() is None and created == []


def test_read_only_tab_is_refused_controls_but_may_estop(console, client):
    wc, panel = client
    console.access = Access("192.0.2.1")  # as if bound off loopback: this tab has not entered the token
    start = next(h for h in panel.gated if getattr(h, "label", "") == "Start tracking")
    wc.send(gui_update(start, True))
    time.sleep(0.5)
    assert not console.runtime.snapshot.tracking, "a tab without the token must not start the robot"
    wc.send(gui_update(console.estop, True))
    assert wait_for(lambda: console.runtime.snapshot.estopped, 2.0), "E-STOP works for every client"


@pytest.mark.wallclock  # its own served console, with a wire client: end to end on real threads and sockets
def test_token_unlocks_the_controls_for_that_tab(scene, tmp_path, make_setup):
    c = Console(scene, make_setup, host="127.0.0.1", port=0, save_dir=tmp_path, runs_dir=tmp_path)
    c.access = Access("192.0.2.1", token="s3cret-token")  # the gate as off loopback, still bound to 127.0.0.1
    c.start()
    wc = WireClient(c.port)
    try:
        assert wc.connected.wait(10.0) and wait_for(lambda: len(c.panels) == 1, 5.0)
        panel = next(iter(c.panels.values()))
        assert all(h.disabled for h in panel.gated), "read-only tabs see the controls disabled"
        wc.send(gui_update(panel.token, "s3cret-token"))
        time.sleep(0.2)
        unlock = next(h for h in panel.client.gui._gui_input_handle_from_uuid.values()
                      if getattr(h, "label", "") == "Unlock controls")
        wc.send(gui_update(unlock, True))
        assert wait_for(lambda: not any(h.disabled for h in panel.gated), 3.0)
        start = next(h for h in panel.gated if h.label == "Start tracking")
        wc.send(gui_update(start, True))
        assert wait_for(lambda: c.runtime.snapshot.tracking, 2.0)
    finally:
        wc.close()
        c.stop()


# ---- commands go through the queue; the runtime applies them


def test_ordering_dropdown_changes_the_decision_tree_mode(console, client):
    wc, panel = client
    wc.send(gui_update(panel.ordering, ordering_label(Ordering.VISIBILITY_ONLY)))
    assert wait_for(lambda: console.runtime.snapshot.settings.ordering is Ordering.VISIBILITY_ONLY, 2.0)
    assert wait_for(lambda: console.runtime.snapshot.plan is not None
                    and console.runtime.snapshot.plan.ordering is Ordering.VISIBILITY_ONLY, 3.0)
    assert console.runtime.snapshot.plan.subordinate is None
    wc.send(gui_update(panel.c, 0.3))
    assert wait_for(lambda: console.runtime.snapshot.settings.c == pytest.approx(0.3), 2.0)
    wc.send(gui_update(panel.n, 12))
    assert wait_for(lambda: console.runtime.snapshot.settings.precision_goals == 12, 2.0)


def test_callbacks_only_queue_the_runtime_applies(console, client, monkeypatch):
    wc, panel = client
    queued: list[object] = []
    monkeypatch.setattr(console.runtime, "submit", queued.append)
    wc.send(gui_update(panel.clearance, 1.5))
    assert wait_for(lambda: queued, 2.0)
    time.sleep(0.2)
    assert console.runtime.pipeline.settings.clearance != 1.5, "nothing is applied outside the control stage"


def test_clicks_add_and_remove_cells_and_the_plan_follows(console, client, scene):
    wc, panel = client
    runtime = console.runtime
    assert wait_for(lambda: runtime.snapshot.plan is not None, 3.0)
    before = runtime.snapshot.plan
    wc.send(gui_update(panel.tool_input, "add cell"))
    assert wait_for(lambda: panel.tool == "add cell", 2.0)
    cell = (10, 14)
    centre = tuple(scene.grid.cell_center(*cell))
    assert not runtime.pipeline.occupied[cell[1], cell[0]]
    wc.send(click_message(centre))
    assert wait_for(lambda: runtime.pipeline.occupied[cell[1], cell[0]], 2.0)
    assert runtime.setup.world.occupied[cell[1], cell[0]], "the simulated world gets the edit too"
    assert wait_for(lambda: runtime.snapshot.plan.stamp > before.stamp + 0.3, 3.0)
    assert runtime.snapshot.plan.cspace.sum() > before.cspace.sum(), "replanned on the edited map"
    # A rectangle takes two clicks.
    wc.send(gui_update(panel.tool_input, "add rectangle"))
    assert wait_for(lambda: panel.tool == "add rectangle", 2.0)
    wc.send(click_message(tuple(scene.grid.cell_center(1, 17))))
    wc.send(click_message(tuple(scene.grid.cell_center(3, 18))))
    assert wait_for(lambda: runtime.pipeline.occupied[17:19, 1:4].all(), 2.0)
    wc.send(gui_update(panel.tool_input, "remove cell"))
    assert wait_for(lambda: panel.tool == "remove cell", 2.0)
    wc.send(click_message(centre))
    assert wait_for(lambda: not runtime.pipeline.occupied[cell[1], cell[0]], 2.0)


def test_save_writes_a_scene_that_loads_back_to_the_edited_map(console, scene, tmp_path):
    runtime = console.runtime
    runtime.submit(EditCells(((10, 14), (11, 14)), True))
    runtime.submit(EditCells(((1, 7),), False))  # a desk cell
    assert wait_for(lambda: runtime.pipeline.occupied[14, 10] and not runtime.pipeline.occupied[7, 1], 2.0)
    notes: list[tuple] = []

    class FakeClient:
        def add_notification(self, *args, **kwargs):
            notes.append(args)

    path = console.save_scene(FakeClient(), "lab_edit")
    assert path == tmp_path / "lab_edit.toml" and notes[-1][0] == "Scene saved"
    loaded = load_scene(path)
    assert np.array_equal(loaded.obstacle_mask(), runtime.pipeline.occupied)
    assert loaded.planner == runtime.snapshot.settings
    assert console.save_scene(FakeClient(), "../../etc/evil") is None and notes[-1][0] == "Not saved"


def test_load_scene_replaces_the_runtime_and_a_bad_file_changes_nothing(console, tmp_path):
    old = console.runtime
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert console.load_scene(None, str(bad)) is False
    assert console.runtime is old and old.started
    assert console.load_scene(None, "l_room") is True
    assert console.runtime is not old and console.scene.name == "l_room" and not old.started
    assert wait_for(lambda: console.runtime.snapshot is not None, 3.0)


# ---- the console never holds the control loop


def test_a_stalled_console_and_a_vanished_client_never_stop_the_control_loop(console, scene, monkeypatch):
    def stall(snap):
        time.sleep(1.5)

    monkeypatch.setattr(console, "_push_fields", stall)
    console.request_redraw()
    wc = WireClient(console.port)
    assert wc.connected.wait(10.0)
    wc.close()  # the tab goes away abruptly
    cycles = console.runtime.stats()["control"].cycles
    time.sleep(2.0)
    stats = console.runtime.stats()["control"]
    assert stats.cycles - cycles >= 18, "control kept its 10 Hz while the console stalled"
    assert all(t.alive for t in console.runtime.threads)


# ---- pure parts


def test_scene_file_round_trip_with_added_and_cleared_cells(scene):
    occupied = scene.obstacle_mask()
    occupied[14, 10] = True
    occupied[7, 1] = False
    added, cleared = edits(scene, occupied)
    assert added == ((10, 14),) and cleared == ((1, 7),)
    text = scene_to_toml(scene, occupied)
    assert "cleared_cells = [[1, 7]]" in text and 'name = "operator edits"' in text
    back = parse_scene(text, source="saved.toml")
    assert np.array_equal(back.obstacle_mask(), occupied)
    assert back.planner == scene.planner and back.robot == scene.robot and back.camera == scene.camera
    assert back.subject == scene.subject and back.simulation.physics_rate_hz == scene.simulation.physics_rate_hz


@settings(max_examples=40, deadline=None)
@given(st.sets(st.tuples(st.integers(0, 20), st.integers(0, 20)), max_size=30))
def test_scene_file_round_trip_any_toggled_cells(toggles):
    scene = load_scene("paper_room")
    occupied = scene.obstacle_mask()
    for ix, iy in toggles:
        occupied[iy, ix] = not occupied[iy, ix]
    text = scene_to_toml(scene, occupied)
    try:
        back = parse_scene(text)
    except SceneError as exc:  # an edit may wall in the robot or the walk: the loader says so in one line
        assert "\n" not in str(exc)
        return
    assert np.array_equal(back.obstacle_mask(), occupied)


def test_save_path_takes_plain_names_only(tmp_path):
    assert save_path(tmp_path, "room-2.toml") == tmp_path / "room-2.toml"
    for bad in ("../x", "/etc/passwd", "a/b", "", ".hidden"):
        with pytest.raises(SceneError):
            save_path(tmp_path, bad)


def _plan(scene, ordering=Ordering.PRECISION_SUBJECT_TO_VISIBILITY):
    settings_ = scene.planner if ordering is None else scene.with_planner(ordering=ordering).planner
    return Planner(scene).step(scene.subject.waypoints[0], scene.robot.start, scene.obstacle_mask(), settings_, 0.0)


def test_ground_image_layers_and_colours(scene):
    painter = GroundPainter(scene)
    px = pixels_per_cell(scene.grid)
    occupied = scene.obstacle_mask()
    occupied[14, 10] = True
    plan = _plan(scene)
    img = painter.compose(occupied, plan, LayerConfig(field=Field.NONE, goals=True, cspace=True))
    assert img.shape == (scene.grid.ny * px, scene.grid.nx * px, 3) and img.dtype == np.uint8

    def at(ix, iy):  # the middle pixel of a cell: rows follow iy (viser lays images flat with row 0 at low y)
        return tuple(int(v) for v in img[iy * px + px // 2, ix * px + px // 2])

    assert at(10, 14) == EDITED
    iy, ix = np.argwhere(scene.obstacle_mask())[0]
    assert sum(at(ix, iy)) < 3 * 90, "obstacles are dark"
    cspace_only = scene.cspace_mask(occupied) & ~occupied
    iy, ix = np.argwhere(cspace_only)[0]
    assert sum(at(ix, iy)) > 3 * 150 and at(ix, iy) != FLOOR, "c-space is lighter than obstacles and not floor"
    iy, ix = np.argwhere(plan.subordinate_within.labels == 2)[0]
    assert at(ix, iy) == GOAL_FINAL
    plain = painter.compose(occupied, None, LayerConfig(field=Field.NONE, goals=False, cspace=False))
    free = np.argwhere(~scene.cspace_mask(occupied))[0]
    assert tuple(int(v) for v in plain[free[0] * px + px // 2, free[1] * px + px // 2]) == FLOOR
    assert CSPACE != FLOOR


@pytest.mark.parametrize("which", list(Field))
def test_every_field_layer_draws(scene, which):
    plan = _plan(scene)
    running = plan.subordinate_within.name
    if which is Field.NONE:
        assert field_values(plan, which, running) is None
        return
    t, mask = field_values(plan, which, running)
    assert t.shape == plan.kappa.shape and mask.any()
    assert t[mask].min() >= 0.0 and t[mask].max() <= 1.0
    img = GroundPainter(scene).compose(scene.obstacle_mask(), plan, LayerConfig(field=which))
    assert img.std() > 10


def test_field_missing_from_a_single_objective_plan_is_not_drawn(scene):
    plan = _plan(scene, Ordering.VISIBILITY_ONLY)
    assert field_values(plan, Field.PRECISION, "visibility") is None
    assert field_values(plan, Field.VISIBILITY, "visibility") is not None


def test_obstacle_mesh_merges_row_runs(scene):
    occupied = np.zeros((4, 6), bool)
    occupied[1, 1:5] = True
    occupied[2, 2] = True
    verts, faces = obstacle_mesh(occupied, scene.grid, 0.3)
    assert verts.shape == (16, 3) and faces.shape == (20, 3)
    r = scene.grid.resolution
    assert verts[:, 0].min() == pytest.approx(r) and verts[:, 0].max() == pytest.approx(5 * r)
    assert verts[:, 2].max() == pytest.approx(0.3)
    v, f = obstacle_mesh(np.zeros((3, 3), bool), scene.grid, 0.3)
    assert len(v) == 0 and len(f) == 0


def test_click_geometry():
    assert ray_to_ground((1.0, 2.0, 3.0), (0.0, 0.0, -1.0)) == (1.0, 2.0)
    assert ray_to_ground((0.0, 0.0, 2.0), (1.0, 0.0, -1.0)) == pytest.approx((2.0, 0.0))
    assert ray_to_ground((0.0, 0.0, 2.0), (0.0, 0.0, 1.0)) is None
    assert ray_to_ground((0.0, 0.0, 2.0), (1.0, 0.0, 0.0)) is None
    assert set(rectangle_cells((3, 1), (1, 2))) == {(x, y) for x in (1, 2, 3) for y in (1, 2)}


def test_camera_view_overlays_even_across_the_seam():
    frame = np.full((360, 1440, 3), 80, np.uint8)
    out = draw_camera_view(frame, detection=(1400, 100, 80, 120), search=(1300, 80, 200, 150),
                           best=(1420, 100, 50, 50), score_map=np.random.default_rng(0).random((101, 151)), width=480)
    assert out.shape == (120, 480, 3)
    assert (out[:, :20] != 80).any() and (out[:, -40:] != 80).any(), "boxes wrap round the 360° seam"


def test_trail_and_history_are_bounded():
    trail = Trail(maxlen=10, min_step=0.1)
    for k in range(100):
        trail.add((k * 0.2, 0.0))
        trail.add((k * 0.2, 0.01))  # too close to the last point: skipped
    assert len(trail.array()) == 10
    h = History(("a",), maxlen=5)
    for k in range(20):
        h.add(k, a=math.nan if k % 2 else float(k))
    t, a = h.data("a")
    assert len(t) == 5 and np.isfinite(a).all()
    # Before a series' first value it is padded, then back-filled with that value (a padded 0 blanks a log axis).
    k = History(("kappa", "speed"), maxlen=6)
    for i in range(3):
        k.add(i, kappa=None, speed=0.5)
    k.add(3, kappa=4.0, speed=0.5)
    k.add(4, kappa=math.nan, speed=0.5)
    k.add(5, kappa=6.0, speed=0.5)
    t, kappa, speed = k.data("kappa", "speed")
    assert kappa.tolist() == [4.0, 4.0, 4.0, 4.0, 4.0, 6.0] and len(t) == len(speed) == 6
    k.clear()
    k.add(0, kappa=None, speed=None)
    k.add(1, kappa=2.0, speed=None)
    assert k.data("kappa")[1].tolist() == [2.0, 2.0] and k.data("speed")[1].tolist() == [0.0, 0.0]


def test_status_shows_leaf_ordering_target_and_link(console):
    snap = console.runtime.snapshot
    text = status_html(snap, console.runtime.stats(), ("a note",), scene_name="paper_room")
    assert snap.settings.ordering.symbol in text and "LINK OK" in text and "a note" in text
    assert "control" in text and ("OK" in text or "LOST" in text or "NO FIX" in text)


def test_ordering_labels_cover_every_ordering():
    assert set(ORDERING_LABELS.values()) == set(Ordering)
    assert all(ORDERING_LABELS[ordering_label(o)] is o for o in Ordering)


def test_tracking_with_a_client_connected_moves_the_robot(console, client):
    wc, panel = client
    start = next(h for h in panel.gated if h.label == "Start tracking")
    world = console.runtime.setup.world
    x0, y0 = world.pose.x, world.pose.y
    wc.send(gui_update(start, True))
    assert wait_for(lambda: console.runtime.snapshot.tracking, 2.0)
    assert wait_for(lambda: math.hypot(world.pose.x - x0, world.pose.y - y0) > 0.05, 8.0)
    console.runtime.submit(SetTracking(False))


def test_colour_bars_label_both_ends_in_the_fields_units(scene):
    from app.console.layers import colour_bar_html

    plan = _plan(scene)
    kappa = colour_bar_html(plan, Field.KAPPA, "")
    valid = plan.kappa_valid & ~plan.cspace
    lo, hi = float(plan.kappa[valid].min()), float(plan.kappa[valid].max())
    assert "κ" in kappa and f"{lo:.3g}" in kappa and f"{hi:.3g}" in kappa and "linear-gradient" in kappa
    potential = colour_bar_html(plan, Field.VISIBILITY, "")
    v = next(o for o in plan.objectives if o.name == "visibility").v
    assert "0 (goal)" in potential and f"{np.log10(v[v > 0].min()):.1f} (far)" in potential
    assert colour_bar_html(plan, Field.NONE, "") == "" and colour_bar_html(None, Field.KAPPA, "") == ""


def test_status_shows_battery_bumper_and_fault(console):
    from dataclasses import replace

    from core.health import Gauge, Level
    from drivers.robot import RobotStatus

    snap = console.runtime.snapshot
    snap = replace(snap, robot_status=RobotStatus(
        link_ok=True, message="rFLEX", battery_v=23.4, bumper=True, fault="bumper contact (front)"),
        health=replace(snap.health, battery=Gauge(23.4, Level.AMBER)))
    text = status_html(snap, {}, ())
    assert "battery 23.4 V" in text and "BUMPER" in text and "FAULT" in text and "bumper contact (front)" in text
