"""Reduced camera views over the bus (app/net/views.py): a camera node's view arrives, decodes and is shown by the
console; a hostile view (a header claiming a huge image, garbage, a PNG, a wrong sender, an unknown camera) is
dropped and counted, the last good view stays, and the console keeps running."""

from __future__ import annotations

import base64
import struct
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from support import wait_for
from zenoh_support import KEY, FakeClock, LocalHub, endpoint, free_port, node, options, stop

from app.net.camera import CameraNode
from app.net.envelope import KEY_ENV, MAX_PAYLOAD_BYTES
from app.net.keys import Kind, Topic, key
from app.net.messages import View
from app.net.views import MAX_VIEW_SIDE_PX, VIEW_WIDTH, RemoteViews, ViewMaker, encode_view
from core.scene import load_scene
from drivers.sim.world import SimWorld

LABELS = {"stationary": "stationary camera", "robot": "robot camera"}


@pytest.fixture(scope="module")
def maker() -> ViewMaker:
    scene = load_scene("paper_room")
    return ViewMaker(scene, scene.camera.height, seed=0)


def jpeg_view(image: np.ndarray, stamp: float) -> View:
    """``image`` (RGB) as a view message, at its own size."""
    ok, data = cv2.imencode(".jpg", image[:, :, ::-1])
    assert ok
    return View(base64.b64encode(data.tobytes()).decode(), stamp)


def claiming(view: View, width: int, height: int) -> View:
    """``view`` with its JPEG's start-of-frame segment rewritten to claim ``width`` × ``height`` px."""
    data = bytearray(base64.b64decode(view.jpeg))
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", height, width)
    return View(base64.b64encode(bytes(data)).decode(), view.stamp)


def without_scan(view: View) -> bytes:
    """``view``'s JPEG cut before its scan: every header, no pixels."""
    data = base64.b64decode(view.jpeg)
    return data[:data.index(b"\xff\xda")]


def test_a_camera_node_s_view_arrives_and_decodes(maker: ViewMaker) -> None:
    clock = FakeClock()
    hub = LocalHub(clock)
    scene = load_scene("paper_room")
    views = RemoteViews(hub.bus("console"), LABELS)
    sizes: list[int] = []
    hub.bus("sizes").subscribe(key("lab", Kind.CAMERA, "stationary", Topic.VIEW), View,
                               lambda m: sizes.append(len(m.body.jpeg)))
    camera = CameraNode(hub.bus("stationary"), "stationary", SimWorld(scene), origin=scene.camera.position,
                        yaw=scene.camera.yaw, mount=None, sim_epoch=clock.t - 10.0, rng=np.random.default_rng(0),
                        clock=clock, views=maker, view_hz=1.0)
    for _ in range(10):  # one second of frames at 10 Hz: one view
        camera.tick()
        clock.t += 0.1
    assert len(sizes) == 1 and sizes[0] < MAX_PAYLOAD_BYTES / 10
    images = views.images(VIEW_WIDTH)
    assert list(images) == ["stationary camera"] and not views.dropped
    image = images["stationary camera"]
    assert image.shape == (120, VIEW_WIDTH, 3) and image.dtype == np.uint8
    # The frame the node renders, reduced: the same room (the noise differs from frame to frame).
    world = camera.world
    full = maker.render(camera.pose(clock.t), world.subject_position(), world.t, world.occupied)
    reduced = cv2.resize(full, (VIEW_WIDTH, 120), interpolation=cv2.INTER_AREA).astype(float)
    assert np.abs(image.astype(float) - reduced).mean() < 12.0 and image.std() > 10.0
    assert views.images(240)["stationary camera"].shape == (60, 240, 3)
    # No odometry yet: a mobile camera has no pose, and publishes no view (nor a bearing).
    mobile = CameraNode(hub.bus("robot"), "robot", SimWorld(scene), origin=None, mount="robot",
                        sim_epoch=clock.t, rng=np.random.default_rng(1), clock=clock, views=maker, view_hz=1.0)
    mobile.tick()
    assert list(views.images(VIEW_WIDTH)) == ["stationary camera"]


def test_even_a_view_of_pure_noise_is_far_under_the_payload_limit() -> None:
    noise = np.random.default_rng(0).integers(0, 256, (360, 1440, 3), dtype=np.uint8)
    assert len(encode_view(noise, 0.0).jpeg) < MAX_PAYLOAD_BYTES / 2


def test_hostile_views_are_dropped_and_counted_and_the_last_good_one_stays(maker: ViewMaker) -> None:
    clock = FakeClock()
    hub = LocalHub(clock)
    console = hub.bus("console")
    views = RemoteViews(console, LABELS)
    stationary = hub.bus("stationary")
    view_key = key("lab", Kind.CAMERA, "stationary", Topic.VIEW)
    good = encode_view(np.full((360, 1440, 3), 90, np.uint8), clock.t)
    stationary.publish(view_key, View, good)
    shown = views.images(VIEW_WIDTH)["stationary camera"]
    wide = np.zeros((10, MAX_VIEW_SIDE_PX + 1, 3), np.uint8)
    png = base64.b64encode(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes()).decode()
    hostile = {
        "bad size": [claiming(good, 60000, 60000), jpeg_view(wide, 0.0), claiming(good, 0, 120)],
        "not base64": [View("%%% not base64 %%%", 0.0)],
        "not a JPEG": [View(base64.b64encode(b"\xff\xd8" + bytes(64)).decode(), 0.0), View(png, 0.0),
                       View(base64.b64encode(np.random.default_rng(0).bytes(5000)).decode(), 0.0)],
        "undecodable": [View(base64.b64encode(without_scan(good)).decode(), 0.0)],
    }
    for reason, bad in hostile.items():
        for view in bad:
            clock.t += 0.01
            stationary.publish(view_key, View, View(view.jpeg, clock.t))
            images = views.images(VIEW_WIDTH)
            assert np.array_equal(images["stationary camera"], shown), reason  # the last good view stays
        assert views.dropped[reason] == len(bad), (reason, views.dropped)
    # Another node on the stationary camera's key: refused by the envelope, never stored.
    hub.bus("robot").publish(view_key, View, encode_view(np.zeros((360, 1440, 3), np.uint8), clock.t + 0.02))
    assert console.rejected["wrong sender"] == 1
    # A camera node the scene does not name: counted, not shown.
    hub.bus("attic").publish(key("lab", Kind.CAMERA, "attic", Topic.VIEW), View, good)
    assert views.dropped["unknown camera"] == 1 and list(views.images(VIEW_WIDTH)) == ["stationary camera"]
    # An older view than the one shown is not news.
    stationary.publish(view_key, View, encode_view(np.zeros((360, 1440, 3), np.uint8), good.stamp - 1.0))
    assert np.array_equal(views.images(VIEW_WIDTH)["stationary camera"], shown)


@pytest.mark.wallclock
def test_the_console_shows_a_camera_node_s_view_and_survives_hostile_ones(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("zenoh")
    from app.cli import build_parser
    from app.console import Console
    from app.console.app import setup_factory
    from app.net.session import Bus
    from app.recording.run import RecordSpec

    port, robot_port = free_port(), free_port()
    processes = [node("robot", "robot", robot_port, (port,), "--sim-epoch", "0"),
                 node("camera", "stationary", free_port(), (port,), "--sim-epoch", "0", "--view-hz", "2")]
    monkeypatch.setenv(KEY_ENV, KEY.secret.decode())
    args = build_parser().parse_args(["console", "--port", "0", "--no-record", "--zenoh", "--zenoh-wait", "30",
                                      "--loopback-only", "--listen", endpoint(port)])
    console: Console | None = None
    buses: list[Bus] = []
    try:
        scene, make_setup = setup_factory(args)
        console = Console(scene, make_setup, port=0, save_dir=tmp_path,
                          record=RecordSpec(enabled=False, root=tmp_path / "runs"))
        console.start()
        assert wait_for(lambda: "stationary camera" in console.camera_images, 60.0)
        setup = console.session.runtime.setup
        assert setup.remote_views is not None
        # A key holder posing as the robot's camera sends a header claiming 60000 x 60000 px, then garbage; a node
        # without the key is not even opened.
        good = setup.remote_views.images(VIEW_WIDTH)["stationary camera"]
        hostile = [claiming(jpeg_view(good, 0.0), 60000, 60000), View("garbage", 0.0)]
        forger = Bus(options(free_port(), (port,)), "robot")
        buses.append(forger)
        intruder = Bus(options(free_port(), (port,)), "intruder")
        buses.append(intruder)
        robot_view = key("lab", Kind.CAMERA, "robot", Topic.VIEW)
        deadline = time.monotonic() + 60.0
        while (setup.remote_views.dropped["bad size"] < 1 or setup.remote_views.dropped["not base64"] < 1
               or setup.robot.bus.rejected["wrong sender"] < 1) and time.monotonic() < deadline:  # type: ignore[attr-defined]
            view = hostile[round(time.monotonic() / 0.3) % len(hostile)]  # one at a time: the newest is decoded
            forger.publish(robot_view, View, View(view.jpeg, time.time()))
            intruder.publish(key("lab", Kind.CAMERA, "stationary", Topic.VIEW), View,
                             View(jpeg_view(good, 0.0).jpeg, time.time()))
            time.sleep(0.3)  # the console decodes at its redraw rate
        assert setup.remote_views.dropped["bad size"] >= 1 and setup.remote_views.dropped["not base64"] >= 1, (
            setup.remote_views.dropped, setup.robot.bus.rejected, setup.robot.bus.accepted)  # type: ignore[attr-defined]
        assert setup.robot.bus.rejected["wrong sender"] >= 1  # type: ignore[attr-defined]
        # The console runs on: new snapshots, the stationary view still updated, no robot camera view.
        stamp = console.session.snapshot.stamp  # type: ignore[union-attr]
        assert wait_for(lambda: console.session.snapshot.stamp > stamp + 1.0, 30.0)  # type: ignore[union-attr]
        assert console._thread is not None and console._thread.is_alive()
        assert "robot camera" not in console.camera_images
        assert console.rates["fields"].hz() > 0.0
    finally:
        for bus in buses:
            bus.close()
        if console is not None:
            console.stop()
        errors = [stop(p) for p in processes]
    assert "Traceback" not in "".join(errors)
