"""The view keeps its per-tick scene nodes (rays, covariance ellipse, velocity arrow, trails) and updates them in
place: after the first tick, pushing snapshots sends property updates and no new scene node. Without a browser and
without the updater thread: the console is built but not started, and the test drives its push methods with the
snapshots of a headless run on the simulated clock, counting the scene messages viser queues."""

from __future__ import annotations

from dataclasses import replace

import pytest
from viser._messages import SceneNodeUpdateMessage, SetSceneNodeVisibilityMessage, _CreateSceneNodeMessage

from app.console import Console
from app.headless import run_headless
from app.pipeline import Snapshot
from app.setup import build_setup

PER_TICK_NODES = {"/target/rays", "/target/covariance", "/robot_velocity", "/trails/robot", "/trails/estimate",
                  "/trails/truth"}


@pytest.fixture(scope="module")
def snapshots(scene) -> list[Snapshot]:
    """The snapshots of every control cycle of a 6 s headless run (the person walks from 5 s)."""
    out: list[Snapshot] = []

    def keep(pipeline, world) -> None:
        assert pipeline.snapshot is not None
        out.append(pipeline.snapshot)

    run_headless(scene, duration=6.0, progress=False, on_cycle=keep)
    return out


@pytest.fixture
def view(scene, tmp_path):
    c = Console(scene, build_setup, port=0, save_dir=tmp_path,
                runs_dir=tmp_path / "runs")
    yield c
    c.stop()


def tick(view: Console, snap: Snapshot) -> None:
    """One updater tick that draws everything (poses, status and fields), as the first tick and every sixth do."""
    view._push_poses(snap)
    view._push_fields(snap)


def test_per_tick_nodes_are_updated_in_place_not_added_every_tick(view, snapshots, monkeypatch):
    queued: list[object] = []
    interface = view.server.scene._websock_interface
    forward = interface.queue_message

    def spy(message) -> None:
        queued.append(message)
        forward(message)

    monkeypatch.setattr(interface, "queue_message", spy)
    tick(view, snapshots[0])
    first = [m.name for m in queued if isinstance(m, _CreateSceneNodeMessage)]
    assert "/world/obstacles" in first  # the map is drawn on the first tick (and again only when it changes)
    queued.clear()
    for snap in snapshots[1:]:
        tick(view, snap)
    assert [m.name for m in queued if isinstance(m, _CreateSceneNodeMessage)] == []
    updated = {m.name for m in queued if isinstance(m, SceneNodeUpdateMessage)}
    assert updated >= PER_TICK_NODES, PER_TICK_NODES - updated  # the nodes did follow the run
    assert view.ray_node.visible and view.covariance_node.visible and view.velocity_node.visible


def test_the_rays_hide_without_an_ok_fix(view, snapshots, monkeypatch):
    """Hidden, not emptied: one visibility message, and the points stay for the next fix."""
    tick(view, snapshots[-1])
    assert view.ray_node.visible
    queued: list[object] = []
    interface = view.server.scene._websock_interface
    forward = interface.queue_message
    monkeypatch.setattr(interface, "queue_message", lambda m: (queued.append(m), forward(m)))
    tick(view, replace(snapshots[-1], estimate=None))
    hidden = [m.name for m in queued if isinstance(m, SetSceneNodeVisibilityMessage) and not m.visible]
    assert {"/target/rays", "/target/covariance"} <= set(hidden)
    assert not view.ray_node.visible and view.velocity_node.visible


def test_an_unchanged_snapshot_sends_nothing_for_the_per_tick_nodes(view, snapshots, monkeypatch):
    """Assigning an equal value is free in viser 1.1.1: a second tick on the same snapshot queues no update of
    those nodes (a re-added node was sent whole every tick)."""
    tick(view, snapshots[-1])
    queued: list[object] = []
    interface = view.server.scene._websock_interface
    forward = interface.queue_message
    monkeypatch.setattr(interface, "queue_message", lambda m: (queued.append(m), forward(m)))
    tick(view, snapshots[-1])
    assert not [m for m in queued if getattr(m, "name", None) in PER_TICK_NODES]
