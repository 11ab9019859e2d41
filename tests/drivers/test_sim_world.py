"""The simulated world: base kinematics and limits, the command failsafe, contact, the subject's walk."""

from __future__ import annotations

import dataclasses
import math

import pytest

from core.messages import Command
from core.scene import load_scene
from drivers.sim.subject import SubjectWalk
from drivers.sim.world import COMMAND_TIMEOUT_S, SimWorld


def open_world():
    scene = load_scene("paper_room")
    return SimWorld(dataclasses.replace(scene, robot=dataclasses.replace(scene.robot, start=(3.0, 4.5), yaw=0.0)))


def drive(world, v, w, seconds, dt=0.02, resend=True):
    for _k in range(round(seconds / dt)):
        if resend:
            world.set_command(Command(v, w, world.t))
        world.step(dt)


def test_straight_line_respects_acceleration():
    w = open_world()
    drive(w, 0.5, 0.0, 0.5)
    assert w.v == pytest.approx(0.35)  # 0.7 m/s^2 for 0.5 s
    drive(w, 0.5, 0.0, 1.0)
    assert w.v == pytest.approx(0.5) and w.pose.yaw == pytest.approx(0.0)
    # Distance: 0.5 * a * t^2 while accelerating (0.714 s to 0.5 m/s), then cruising.
    t_acc = 0.5 / 0.7
    expected = 0.5 * 0.7 * t_acc**2 + 0.5 * (1.5 - t_acc)
    assert w.pose.x - 3.0 == pytest.approx(expected, abs=0.01)


def test_turning_follows_an_exact_arc():
    w = open_world()
    w.v, w.omega = 0.3, 0.6
    drive(w, 0.3, 0.6, 1.0)
    radius = 0.5
    yaw = 0.6
    assert w.pose.x == pytest.approx(3.0 + radius * math.sin(yaw), abs=1e-9)
    assert w.pose.y == pytest.approx(4.5 + radius * (1 - math.cos(yaw)), abs=1e-9)


def test_base_stops_by_itself_when_commands_stop():
    w = open_world()
    drive(w, 0.5, 0.0, 2.0)
    w.set_command(Command(0.5, 0.0, w.t))
    drive(w, 0, 0, COMMAND_TIMEOUT_S, resend=False)
    assert w.v == pytest.approx(0.5)  # still fresh
    drive(w, 0, 0, 1.0, resend=False)
    assert w.v == 0.0


def test_contact_halts_the_base():
    w = open_world()
    w.pose = dataclasses.replace(w.pose, x=5.5, y=1.8)  # clear of the subject, facing the east wall
    drive(w, 0.6, 0.0, 3.0)  # towards the east wall
    assert w.bumps > 0 and w.clearance() == pytest.approx(0.0, abs=0.02)
    assert w.pose.x + 0.315 <= 6.3 + 1e-9
    drive(w, -0.3, 0.0, 1.0)  # backing away is allowed
    assert w.clearance() > 0.1


def test_subject_walk_timing():
    scene = load_scene("paper_room")
    walk = SubjectWalk(scene.subject)
    assert walk.position(0.0) == pytest.approx(scene.subject.waypoints[0])
    assert walk.position(scene.subject.start_delay) == pytest.approx(scene.subject.waypoints[0])
    assert walk.position(walk.end_time + 10) == pytest.approx(scene.subject.waypoints[-1])
    mid = walk.position(scene.subject.start_delay + 1.0)
    assert math.dist(mid, scene.subject.waypoints[0]) == pytest.approx(scene.subject.speed, rel=1e-9)
