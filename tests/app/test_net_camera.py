"""Camera nodes and the pipeline's remote bearings (app/net/camera.py) on an in-memory bus with a fake wall clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from zenoh_support import FakeClock, LocalHub

from app.net.camera import HORIZON_S, PAIR_S, CameraNode, PoseHistory, RemoteBearings
from app.net.envelope import Message
from app.net.messages import Odometry
from core.geometry import bearing
from core.messages import Bearing, Pose2D
from core.scene import load_scene
from drivers.sim.world import SimWorld

SCENE = load_scene("paper_room")


def cameras(clock: FakeClock, epoch: float) -> tuple[LocalHub, CameraNode, CameraNode, RemoteBearings]:
    hub = LocalHub(clock)
    stationary = CameraNode(hub.bus("stationary"), "stationary", SimWorld(SCENE), origin=SCENE.camera.position,
                            mount=None, sim_epoch=epoch, rng=np.random.default_rng(0))
    mobile = CameraNode(hub.bus("robot"), "robot", SimWorld(SCENE), origin=None, mount="robot", sim_epoch=epoch,
                        rng=np.random.default_rng(1))
    remote = RemoteBearings(hub.bus("console"), "stationary", "robot", clock=clock)
    return hub, stationary, mobile, remote


def odometry(hub: LocalHub, pose: Pose2D, stamp: float) -> None:
    from app.net.keys import Kind, Topic, key

    hub.bus("robot").publish(key("lab", Kind.ROBOT, "robot", Topic.ODOMETRY), Odometry, Odometry(pose, stamp), stamp)


def test_both_cameras_see_the_same_person_at_the_shared_simulation_time() -> None:
    clock = FakeClock()
    epoch = clock.t - 7.0  # the run began 7 s ago: the person walks, in sight of both
    hub, stationary, mobile, remote = cameras(clock, epoch)
    robot = Pose2D(*SCENE.robot.start, SCENE.robot.yaw)
    odometry(hub, robot, clock.t)
    clock.t += 0.05
    stationary._clock = mobile._clock = clock  # the nodes' frames at the fake clock's time
    stationary.tick()
    mobile.tick()
    s, m = remote.step(robot, now=100.0)
    person = SimWorld(SCENE).walk.position(clock.t - epoch)  # an independent walk at the run's time
    noise = 4 * SCENE.simulation.bearing_noise + 1e-9
    assert s is not None and m is not None and remote.frames_ok == (True, True)
    assert s.camera == "stationary" and m.camera == "mobile"
    assert abs(math.remainder(s.bearing - bearing(SCENE.camera.position, person), math.tau)) <= noise
    assert abs(math.remainder(m.bearing - bearing((robot.x, robot.y), person), math.tau)) <= noise
    assert s.stamp == m.stamp == 100.0  # no age: stamped now on the pipeline's clock


def test_old_bearings_are_dropped_and_ages_are_carried() -> None:
    clock = FakeClock()
    hub, stationary, _mobile, remote = cameras(clock, clock.t)
    stationary._clock = clock
    stationary.tick()
    clock.t += 0.1
    s, m = remote.step(Pose2D(0, 0, 0), now=50.0)
    assert s is not None and s.stamp == pytest.approx(49.9) and m is None  # no odometry: the mobile node is blind
    assert remote.frames_ok == (True, False)
    s, _ = remote.step(Pose2D(0, 0, 0), now=50.05)  # no new frame since: still usable, but not a new frame
    assert s is not None and remote.frames_ok == (False, False)
    clock.t += HORIZON_S
    s, _ = remote.step(Pose2D(0, 0, 0), now=50.4)
    assert s is None and remote.frames_ok == (False, False) and not remote.dropped  # used, then aged out
    from app.net.keys import Kind, Topic, key

    late = Bearing("stationary", SCENE.camera.position, 1.0, clock.t - HORIZON_S - 0.01)  # delayed on the way
    hub.bus("stationary").publish(key("lab", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None, late)
    s, _ = remote.step(Pose2D(0, 0, 0), now=50.5)
    assert s is None and remote.dropped == {"too old": 1}


def test_a_pair_taken_too_far_apart_keeps_only_the_newer() -> None:
    clock = FakeClock()
    hub, stationary, mobile, remote = cameras(clock, clock.t)
    stationary._clock = mobile._clock = clock
    robot = Pose2D(*SCENE.robot.start, SCENE.robot.yaw)
    odometry(hub, robot, clock.t)
    mobile.tick()
    clock.t += PAIR_S + 0.01
    odometry(hub, robot, clock.t)
    stationary.tick()
    s, m = remote.step(robot, now=10.0)
    assert s is not None and m is None and remote.dropped["unpaired"] == 1


def test_an_inconsistent_or_foreign_report_is_not_used() -> None:
    clock = FakeClock()
    hub, _, _, remote = cameras(clock, clock.t)
    from app.net.keys import Kind, Topic, key

    liar = hub.bus("stationary")
    liar.publish(key("lab", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None,
                 Bearing("robot", (1.0, 1.0), 0.0, clock.t))  # names another camera
    liar.publish(key("lab", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None,
                 Bearing("stationary", (1.0, 1.0), 0.0, clock.t, score=7.0))  # a score out of [0, 1]
    hub.bus("elsewhere").publish(key("lab", Kind.CAMERA, "elsewhere", Topic.BEARING), Bearing | None,
                                 Bearing("elsewhere", (1.0, 1.0), 0.0, clock.t))  # not one of the pipeline's
    assert remote.step(Pose2D(0, 0, 0), 1.0) == (None, None) and remote.dropped["inconsistent"] == 2


def msg(pose: Pose2D, stamp: float) -> Message:
    return Message("k", "robot", stamp, 1, Odometry(pose, stamp))


def test_pose_history_interpolates_and_extrapolates_only_a_little() -> None:
    history = PoseHistory()
    assert history.at(0.0) is None
    history.add(msg(Pose2D(0.0, 0.0, math.pi - 0.1), 10.0))
    history.add(msg(Pose2D(1.0, 2.0, -math.pi + 0.1), 10.1))
    history.add(msg(Pose2D(9.0, 9.0, 0.0), 10.05))  # out of order: ignored
    mid = history.at(10.05)
    assert mid is not None and (mid.x, mid.y) == pytest.approx((0.5, 1.0))
    assert abs(abs(mid.yaw) - math.pi) < 1e-9  # across the wrap, not through zero
    assert history.at(10.1 + 0.05) is not None
    assert history.at(10.1 + 0.11) is None
