"""The shared command check and the simulated base's refusal: a non-finite or out-of-range command never moves a
base; it stops it and latches a fault until the deliberate reset."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.messages import Command
from core.scene import load_scene
from drivers.robot import LIMIT_TOLERANCE, command_fault
from drivers.sim.robot import SimRobot
from drivers.sim.world import SimWorld

MAX_V, MAX_OMEGA = 1.3, 1.5

BAD_VALUES = [math.nan, math.inf, -math.inf, 1e300, -1e300, 10**400, MAX_V * (1 + 1e-6) + 1.0]


@pytest.mark.parametrize("value", BAD_VALUES, ids=repr)
@pytest.mark.parametrize("axis", ["v", "omega"])
def test_non_finite_and_out_of_range_values_are_refused(value, axis: str) -> None:
    command = Command(value, 0.0, 0.0) if axis == "v" else Command(0.0, value, 0.0)
    reason = command_fault(command, MAX_V, MAX_OMEGA)
    assert reason is not None and reason.startswith("refused command") and "\n" not in reason


@pytest.mark.parametrize("value", ["1.0", None, True, [1.0], 1 + 0j], ids=repr)
def test_values_that_are_not_real_numbers_are_refused(value) -> None:
    assert command_fault(Command(value, 0.0, 0.0), MAX_V, MAX_OMEGA) == (
        f"refused command: v is not a number ({type(value).__name__})")


@pytest.mark.parametrize("max_v, max_omega", [(math.nan, 1.5), (1.3, math.inf), (0.0, 1.5), (1.3, -1.0),
                                               (None, 1.5)], ids=repr)
def test_broken_limits_refuse_every_command(max_v, max_omega) -> None:
    reason = command_fault(Command(0.0, 0.0, 0.0), max_v, max_omega)
    assert reason is not None and "limits" in reason


def test_the_reason_names_the_values() -> None:
    assert command_fault(Command(math.nan, 0.0, 0.0), MAX_V, MAX_OMEGA) == "refused command v=nan omega=0"
    assert command_fault(Command(0.0, -2.0, 0.0), MAX_V, MAX_OMEGA) == (
        "refused command v=0 omega=-2: |omega| above 1.5 rad/s")


@given(v=st.floats(-MAX_V, MAX_V), omega=st.floats(-MAX_OMEGA, MAX_OMEGA),
       kind=st.sampled_from([float, np.float32, np.float64]))
def test_every_finite_command_within_the_limits_passes(v: float, omega: float, kind) -> None:
    assert command_fault(Command(kind(v), kind(omega), 0.0), MAX_V * 1.0000001, MAX_OMEGA * 1.0000001) is None


@given(v=st.floats(allow_nan=True, allow_infinity=True), omega=st.floats(allow_nan=True, allow_infinity=True))
def test_a_passing_command_is_always_finite_and_inside_the_tolerance(v: float, omega: float) -> None:
    if command_fault(Command(v, omega, 0.0), MAX_V, MAX_OMEGA) is None:
        assert math.isfinite(v) and math.isfinite(omega)
        assert abs(v) <= MAX_V * (1 + LIMIT_TOLERANCE) and abs(omega) <= MAX_OMEGA * (1 + LIMIT_TOLERANCE)


def open_robot() -> tuple[SimRobot, SimWorld]:
    scene = load_scene("paper_room")
    world = SimWorld(dataclasses.replace(scene, robot=dataclasses.replace(scene.robot, start=(3.0, 4.5), yaw=0.0)))
    return SimRobot(world), world


def drive(robot: SimRobot, world: SimWorld, v: float, omega: float, seconds: float, dt: float = 0.02) -> None:
    for _ in range(round(seconds / dt)):
        robot.send(Command(v, omega, world.t))
        world.step(dt)


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e9], ids=repr)
def test_sim_robot_stops_on_a_refused_command_and_latches_until_the_reset(value: float) -> None:
    robot, world = open_robot()
    limit = world.scene.robot.max_speed
    drive(robot, world, 0.8 * limit, 0.0, 1.0)
    assert world.v > 0.5 * limit and robot.status().fault == ""
    drive(robot, world, value, 0.0, 0.02)
    fault = robot.status().fault
    assert fault.startswith("refused command v=") and math.isfinite(world.v)
    drive(robot, world, 0.8 * limit, 0.0, 2.0)  # valid commands do nothing while the fault holds
    assert world.v == 0.0 and robot.status().fault == fault
    x = world.pose.x
    robot.clear_fault()
    assert robot.status().fault == ""
    drive(robot, world, -0.5 * limit, 0.0, 1.0)  # backwards: the room is small
    assert world.v < 0.0 and world.pose.x < x


def test_sim_robot_refuses_a_stamp_free_nan_turn_and_keeps_the_world_finite() -> None:
    robot, world = open_robot()
    drive(robot, world, 0.0, math.nan, 0.5)
    state = world.state()
    assert all(math.isfinite(x) for x in (state.v, state.omega, state.robot.x, state.robot.y, state.robot.yaw))
    assert robot.status().fault == "refused command v=0 omega=nan" and robot.status().bumper is None


@settings(max_examples=100, deadline=None)
@given(commands=st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                                   st.floats(allow_nan=True, allow_infinity=True)), min_size=1, max_size=20))
def test_no_command_sequence_drives_the_sim_base_beyond_its_limits(commands) -> None:
    robot, world = open_robot()
    r = world.scene.robot
    for v, omega in commands:
        robot.send(Command(v, omega, world.t))
        world.step(0.05)
        assert math.isfinite(world.v) and abs(world.v) <= r.max_speed
        assert math.isfinite(world.omega) and abs(world.omega) <= r.max_turn_rate
    refused = any(command_fault(Command(v, w, 0.0), r.max_speed, r.max_turn_rate) for v, w in commands)
    assert bool(robot.status().fault) == refused
