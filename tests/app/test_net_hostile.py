"""A key holder's node sending hostile but well-formed data (poses off the map, huge angles, bearings from nowhere):
the pipeline on its twins keeps running and never commands anything but finite, in-limit velocities."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from zenoh_support import FakeClock, LocalHub

from app.net.camera import RemoteBearings
from app.net.keys import Kind, Topic, key
from app.net.messages import Odometry, RobotReport
from app.net.robot import RemoteRobot, plausible
from app.pipeline import Pipeline
from app.setup import BearingTap
from core.messages import Bearing, Pose2D
from core.scene import load_scene
from drivers.robot import RobotStatus, command_fault

SCENE = load_scene("paper_room")
finite = st.floats(-1e300, 1e300, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite, st.floats(0.0, 1.0)))
def test_hostile_node_data_never_yields_a_bad_command(pose: tuple[float, float, float],
                                                       seen: tuple[float, float, float, float]) -> None:
    clock = FakeClock()
    hub = LocalHub(clock)
    robot = RemoteRobot(hub.bus("console"), "robot", clock=clock)
    pipeline = Pipeline(SCENE, robot, BearingTap(RemoteBearings(hub.bus("console"), "stationary", "robot",
                                                                clock=clock)), tracking=True)
    node, camera = hub.bus("robot"), hub.bus("stationary")
    ox, oy, angle, score = seen
    for k in range(6):
        node.publish(key("lab", Kind.ROBOT, "robot", Topic.ODOMETRY), Odometry, Odometry(Pose2D(*pose), clock.t))
        node.publish(key("lab", Kind.ROBOT, "robot", Topic.STATUS), RobotReport,
                     RobotReport(RobotStatus(True), False, "console"))
        camera.publish(key("lab", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None,
                       Bearing("stationary", (ox, oy), angle, clock.t, score))
        node.publish(key("lab", Kind.CAMERA, "robot", Topic.BEARING), Bearing | None,
                     Bearing("robot", (pose[0], pose[1]), -angle, clock.t, score))
        now = 0.1 * k
        pipeline.sense(now)
        pipeline.plan(now)
        command = pipeline.control(now, 0.1).command
        assert command_fault(command, SCENE.robot.max_speed, SCENE.robot.max_turn_rate) is None
        assert math.isfinite(command.v) and math.isfinite(command.omega)
        clock.t += 0.1
    if plausible(pose[0], pose[1]):
        assert robot.pose() == pytest.approx(Pose2D(*pose))
    else:
        assert robot.pose() is None and robot.implausible == 6
