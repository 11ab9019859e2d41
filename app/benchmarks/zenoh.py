"""Zenoh benchmarks: the cost of sealing and opening a message, and latency from a camera frame to a robot command.

Everything runs in this process on loopback (``tcp/127.0.0.1``, multicast scouting off): three Zenoh sessions, a
camera's, the pipeline's and a simulated robot node's. A camera frame's bearing is published stamped with its
time; on its arrival the pipeline senses and runs its control stage (the real ``Pipeline`` on a ``RemoteRobot``
and ``RemoteBearings``), which sends the command; the latency is from the frame's stamp to the command's arrival
at the robot node. Frames go one at a time (no queueing). The anchor, measured in the same run, is a raw Zenoh
put of the same size between two sessions of its own, unsealed, with no pipeline: ``ratio`` is end-to-end p50
over the anchor's p50; ``pipeline_p50_ms`` is the sense and control stages' own time inside it. Seal and open
are CPU time per message (``time.process_time``) for a bearing (about 300 bytes); ``hmac_share`` is the
HMAC-SHA256 alone over the seal's (or the open's).
"""

from __future__ import annotations

import hashlib
import hmac
import statistics
import threading
import time

import numpy as np

from app.net.camera import RemoteBearings
from app.net.envelope import Message, Opener, Sealer, SiteKey
from app.net.keys import Kind, Topic, key
from app.net.messages import RobotOrder
from app.net.robot import RemoteRobot, RobotNode
from app.net.session import Bus, NetOptions, open_session
from app.pipeline import Pipeline
from app.robots import RobotKind, make_robot, make_world
from app.setup import BearingTap
from core.messages import Bearing
from core.scene import load_scene

KEY = SiteKey(b"benchmark key, not a secret at all")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _options(listen: int, connect: tuple[int, ...] = ()) -> NetOptions:
    return NetOptions("bench", KEY, (f"tcp/127.0.0.1:{listen}",), tuple(f"tcp/127.0.0.1:{p}" for p in connect),
                      loopback_only=True)


def _percentiles(samples: list[float]) -> tuple[float, float]:
    ordered = sorted(samples)
    return statistics.median(ordered), ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]


def _seal_open(n: int) -> list[dict]:
    bearing_key = key("bench", Kind.CAMERA, "stationary", Topic.BEARING)
    sealer = Sealer("bench", "stationary", KEY)
    opener = Opener("bench", KEY)
    b = Bearing("stationary", (2.4, 0.9), 1.2345678901234567, time.time(), 0.987654321)
    start = time.process_time()
    payloads = [sealer.seal(bearing_key, Bearing | None, b) for _ in range(n)]
    seal_us = (time.process_time() - start) / n * 1e6
    start = time.process_time()
    opened = sum(opener.open(bearing_key, p, Bearing | None) is not None for p in payloads)
    open_us = (time.process_time() - start) / n * 1e6
    mac_key = KEY.for_site("bench")
    text = payloads[0][32:]
    start = time.process_time()
    for _ in range(n):
        hmac.new(mac_key, text, hashlib.sha256).digest()
    mac_us = (time.process_time() - start) / n * 1e6
    assert opened == n
    return [
        {"name": "seal a bearing (CPU)", "value": seal_us, "unit": "us", "bytes": len(payloads[0]),
         "hmac_share": round(mac_us / seal_us, 3), "messages": n},
        {"name": "open a bearing (CPU)", "value": open_us, "unit": "us", "hmac_share": round(mac_us / open_us, 3)},
    ]


def _latency(frames: int) -> list[dict]:
    scene = load_scene("paper_room")
    pipeline_port, robot_port, camera_port = _free_port(), _free_port(), _free_port()
    pipeline_bus = Bus(_options(pipeline_port), "console")
    robot_bus = Bus(_options(robot_port, (pipeline_port,)), "robot")
    camera_bus = Bus(_options(camera_port, (pipeline_port,)), "stationary")
    buses = (camera_bus, robot_bus, pipeline_bus)
    stop = threading.Event()
    try:
        world = make_world(RobotKind.SIM, scene)
        base, _ = make_robot(RobotKind.SIM, world, seed=0)
        node = RobotNode(robot_bus, "robot", base, scene=scene.name, world=world, sim_epoch=time.time())
        ticker = threading.Thread(target=node.run, args=(stop,), daemon=True)
        ticker.start()
        robot = RemoteRobot(pipeline_bus, "robot")
        bearings = RemoteBearings(pipeline_bus, "stationary", "robot")
        pipeline = Pipeline(scene, robot, BearingTap(bearings), tracking=True)
        t0 = time.monotonic()
        lock = threading.Lock()

        cycle_ms: list[float] = []

        def frame_arrived(message: Message) -> None:
            bearings.receive(message)
            with lock:  # one cycle at a time, as the pipeline's stages run
                start = time.perf_counter()
                now = time.monotonic() - t0
                pipeline.sense(now)
                pipeline.control(now, 0.1)
                cycle_ms.append((time.perf_counter() - start) * 1e3)

        pipeline_bus.subscribe(key("bench", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None, frame_arrived)
        arrived: dict[str, float] = {}
        got = threading.Event()

        def order_arrived(message: Message) -> None:
            arrived["at"] = time.time()
            arrived["sent"] = message.body.command.stamp
            got.set()

        robot_bus.subscribe(key("bench", Kind.ROBOT, "robot", Topic.COMMAND), RobotOrder, order_arrived)
        raw_got = threading.Event()
        raw_at: list[float] = []

        def raw_arrived(sample: object) -> None:
            raw_at.append(time.time())
            raw_got.set()

        raw_port = _free_port()
        raw_sessions = [open_session(_options(raw_port)), open_session(_options(_free_port(), (raw_port,)))]
        raw_subscriber = raw_sessions[0].declare_subscriber("bench/raw", raw_arrived)
        raw_publisher = raw_sessions[1].declare_publisher("bench/raw")
        deadline = time.monotonic() + 10.0
        while not robot.status().link_ok and time.monotonic() < deadline:
            time.sleep(0.05)
        bearing_key = key("bench", Kind.CAMERA, "stationary", Topic.BEARING)
        origin = scene.camera.position
        rng = np.random.default_rng(0)
        end_to_end: list[float] = []
        raw: list[float] = []
        for i in range(frames + 10):  # the first 10 warm the routes and the pipeline up
            got.clear()
            stamp = time.time()
            camera_bus.publish(bearing_key, Bearing | None, Bearing("stationary", origin, float(rng.uniform(1, 2)),
                                                                    stamp), stamp)
            # Wait for the command this frame caused (stamped after the frame), not the robot node's own traffic.
            while got.wait(1.0) and arrived["sent"] < stamp:
                got.clear()
            if i >= 10 and arrived.get("sent", 0.0) >= stamp:
                end_to_end.append((arrived["at"] - stamp) * 1e3)
            raw_got.clear()
            sent = time.time()
            raw_publisher.put(b"x" * 300)
            if raw_got.wait(1.0) and i >= 10:
                raw.append((raw_at[-1] - sent) * 1e3)
            time.sleep(0.005)
        raw_subscriber.undeclare()
        for session in raw_sessions:
            session.close()
    finally:
        stop.set()
        for bus in buses:
            bus.close()
    p50, p95 = _percentiles(end_to_end)
    r50, r95 = _percentiles(raw)
    return [
        {"name": "frame -> robot command over zenoh, p50", "value": p50, "unit": "ms", "p95_ms": round(p95, 3),
         "frames": len(end_to_end), "ratio": round(p50 / r50, 2),
         "pipeline_p50_ms": round(statistics.median(cycle_ms), 3)},
        {"name": "anchor: raw zenoh put on loopback, p50", "value": r50, "unit": "ms", "p95_ms": round(r95, 3)},
    ]


def run(quick: bool = False) -> list[dict]:
    return _seal_open(1000 if quick else 20000) + _latency(30 if quick else 300)
