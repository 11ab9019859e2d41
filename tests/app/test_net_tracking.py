"""The must-show run: a headless runtime and three node processes on loopback (two cameras, one robot) track in
simulation; a camera node killed is shown lost within 1 s, and tracking recovers when it is restarted."""

from __future__ import annotations

import time

import pytest
from zenoh_support import free_port, node, options, stop

from app.net.headless import run_remote
from app.pipeline import Snapshot
from app.setup import Setup, SetupOptions
from core.health import Level
from core.messages import TargetState
from core.scene import load_scene

pytest.importorskip("zenoh")
pytestmark = pytest.mark.wallclock

KILL_AT_S, RESTART_AT_S, DURATION_S = 14.0, 20.0, 32.0


def test_tracking_over_zenoh_survives_a_killed_camera_node() -> None:
    scene = load_scene("paper_room")
    # The person stands at the walk's start (in sight of both cameras) for the whole test: what is tested is the
    # network (a lost node, its return), not the robot's race against the walk on a loaded machine.
    epoch = f"{time.time() + 120.0:.3f}"
    port, robot_port = free_port(), free_port()
    epoch_flag = ("--sim-epoch", epoch)
    robot = node("robot", "robot", robot_port, (port,), *epoch_flag)
    mobile = node("camera", "robot", free_port(), (port, robot_port), *epoch_flag)
    stationary_port = free_port()
    stationary = [node("camera", "stationary", stationary_port, (port,), *epoch_flag)]
    samples: list[tuple[float, Snapshot]] = []
    events: dict[str, float] = {}

    def on_sample(elapsed: float, snapshot: Snapshot, setup: Setup) -> None:
        samples.append((elapsed, snapshot))
        if elapsed >= KILL_AT_S and "killed" not in events:
            stationary[0].kill()  # SIGKILL: no goodbye
            events["killed"] = elapsed
        if elapsed >= RESTART_AT_S and "restarted" not in events:
            stationary.append(node("camera", "stationary", stationary_port, (port,), *epoch_flag))
            events["restarted"] = elapsed

    try:
        summary = run_remote(scene, DURATION_S, SetupOptions.parse(net=options(port), net_wait_s=30.0), on_sample)
    finally:
        errors = [stop(p) for p in (robot, mobile, *stationary)]
    assert set(summary["refused_messages"]) <= {"too old"}, summary  # only what a badly loaded machine may delay
    assert summary["dropped_bearings"].keys() <= {"too old", "unpaired"}, summary

    before = [s for e, s in samples if KILL_AT_S - 5.0 <= e < events["killed"]]
    assert sum(s.estimate is not None and s.estimate.state is TargetState.OK for s in before) >= 0.8 * len(before)
    assert all(s.health.stationary_camera.level is Level.OK for s in before)
    # Lost within 1 s of the kill (the gauge is RED, the fix is gone), and it stays so while the node is down.
    red_at = next(e for e, s in samples if e > events["killed"] and s.health.stationary_camera.level is Level.RED)
    assert red_at - events["killed"] <= 1.0 + 0.1, (red_at, events)  # 0.1: the period of these samples
    down = [s for e, s in samples if red_at <= e < events["restarted"]]
    assert all(s.health.stationary_camera.level is Level.RED for s in down)
    assert all(s.estimate is None or s.estimate.state is not TargetState.OK for s in down[-10:])
    # Recovered: the camera's gauge is OK again and the track is OK for most of the last seconds.
    after = [s for e, s in samples if e >= DURATION_S - 5.0]
    assert all(s.health.stationary_camera.level is Level.OK for s in after)
    assert sum(s.estimate is not None and s.estimate.state is TargetState.OK for s in after) >= 0.8 * len(after)
    assert summary["final_link_ok"] and all(s.robot_status.link_ok for _, s in samples[-20:])
    assert "camera node stationary" in errors[-1]
