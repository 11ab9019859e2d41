"""The control stage (core/controller.py): it follows the tree; no plan, gain or pose makes it emit a bad command."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.compose import Leaf, SolvedObjective
from core.controller import Controller
from core.errors import SettingsError
from core.grid import FREE, GOAL
from core.limits import apply_settings
from core.messages import Command, Pose2D
from core.planner import Plan, Planner
from core.scene import Ordering, Scene, load_scene

SCENE = load_scene("paper_room")
NY, NX = SCENE.grid.shape
XS, YS = np.meshgrid(np.arange(NX), np.arange(NY))
#: v = 1 - phi rising eastwards, so phi descends towards +x everywhere.
EAST = np.clip(0.2 + 0.03 * XS, 1e-3, 0.99).astype(np.float64)
START = Pose2D(SCENE.robot.start[0], SCENE.robot.start[1], 0.0)
DT = 0.1
C = 0.6

HOSTILE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324]),
)


def plan_of(v: np.ndarray, labels: np.ndarray | None = None) -> Plan:
    """A single-objective plan on ``v`` (1 - phi); no goal cells unless ``labels`` says so."""
    labels = np.full(v.shape, FREE, dtype=np.int8) if labels is None else labels
    shape = SCENE.grid.shape
    return Plan(
        stamp=0.0,
        target=(1.0, 1.0),
        ordering=Ordering.PRECISION_ONLY,
        dominant=SolvedObjective("precision", labels, v),
        subordinate=None,
        subordinate_within=None,
        kappa=np.zeros(shape),
        kappa_valid=np.ones(shape, dtype=bool),
        visible=np.ones(shape, dtype=bool),
        cspace=np.zeros(shape, dtype=bool),
    )


def assert_safe(controller: Controller, command: Command) -> None:
    """The command is finite and inside the base's speed and turn-rate limits."""
    assert math.isfinite(command.v) and math.isfinite(command.omega)
    assert abs(command.v) <= controller.limits.max_speed * (1 + 1e-9)
    assert abs(command.omega) <= controller.limits.max_turn_rate * (1 + 1e-9)


def assert_fault(controller: Controller, plan: Plan | None, pose: Pose2D, c: float, dt: float, reason: str) -> None:
    out = controller.step(plan, pose, c, 1.0, dt)
    assert out.decision.leaf is Leaf.FAULT
    assert out.command == Command.stop(1.0)
    assert reason in out.decision.reason and "\n" not in out.decision.reason


def test_a_running_plan_gives_a_rate_limited_command_towards_descent() -> None:
    controller = Controller(SCENE)
    out = controller.step(plan_of(EAST), START, C, 0.0, DT)
    assert out.decision.leaf is Leaf.RUNNING and out.decision.reason == ""
    assert out.decision.velocity[0] > 0.0
    # Facing east, the base drives forwards, no faster than one period of acceleration from rest.
    assert 0.0 < out.command.v <= controller.limits.max_accel * DT + 1e-12
    assert controller.previous == out.command


def test_no_plan_holds_still_without_a_fault() -> None:
    out = Controller(SCENE).step(None, START, C, 0.0, DT)
    assert out.decision.leaf is Leaf.NO_TARGET
    assert out.command == Command.stop(0.0)


def test_at_a_goal_the_command_is_a_stop() -> None:
    labels = np.full(EAST.shape, GOAL, dtype=np.int8)
    out = Controller(SCENE).step(plan_of(EAST, labels), START, C, 0.0, DT)
    assert out.decision.leaf is Leaf.CONVERGED and out.command.v == 0.0


@pytest.mark.parametrize("c", [math.nan, math.inf, -math.inf, 0.0, -0.6, True])
def test_a_bad_gain_is_a_fault_stop(c: float) -> None:
    assert_fault(Controller(SCENE), plan_of(EAST), START, c, DT, "c must be a finite number > 0")


@pytest.mark.parametrize("field", ["x", "y", "yaw"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_pose_is_a_fault_stop(field: str, value: float) -> None:
    pose = dataclasses.replace(START, **{field: value})
    assert_fault(Controller(SCENE), plan_of(EAST), pose, C, DT, f"pose.{field} must be a finite number")


@pytest.mark.parametrize("x, y", [(1e308, 1.0), (1.0, -1e308), (-6.4, 1.0), (1.0, 12.7)])  # the map is 6.3 m square
def test_a_pose_far_off_the_map_is_a_fault_stop(x: float, y: float) -> None:
    assert_fault(Controller(SCENE), plan_of(EAST), Pose2D(x, y, 0.0), C, DT, "off the map")


def test_a_pose_just_off_the_map_holds_still_without_a_fault() -> None:
    out = Controller(SCENE).step(plan_of(EAST), Pose2D(-0.5, 1.0, 0.0), C, 0.0, DT)
    assert out.decision.leaf is Leaf.BLOCKED and out.command == Command.stop(0.0)


@pytest.mark.parametrize("dt", [math.nan, math.inf, 0.0, -0.1])
def test_a_bad_period_is_a_fault_stop(dt: float) -> None:
    assert_fault(Controller(SCENE), plan_of(EAST), START, C, dt, "dt must be a finite number > 0")


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_field_is_a_fault_stop(value: float) -> None:
    v = EAST.copy()
    v[:, :] = value
    assert_fault(Controller(SCENE), plan_of(v), START, C, DT, "decision ")


@pytest.mark.parametrize("shape", [(2, 3), (NY, NX + 1), (NX * NY,)])
def test_a_plan_for_another_grid_is_a_fault_stop(shape: tuple[int, ...]) -> None:
    plan = plan_of(EAST, np.full(shape, FREE, dtype=np.int8))
    assert_fault(Controller(SCENE), plan, START, C, DT, f"plan precision.labels is {shape}, the grid is {(NY, NX)}")


def test_broken_base_limits_refuse_every_moving_command() -> None:
    robot = dataclasses.replace(SCENE.robot, max_speed=math.nan)
    controller = Controller(dataclasses.replace(SCENE, robot=robot))
    assert_fault(controller, plan_of(EAST), START, C, DT, "command: |v| must be at most nan m/s")


def test_a_fault_forgets_the_motion_history() -> None:
    controller = Controller(SCENE)
    for k in range(5):
        controller.step(plan_of(EAST), START, C, k * DT, DT)
    assert controller.previous.v > 0.0
    controller.step(plan_of(EAST), START, math.nan, 1.0, DT)
    assert controller.previous == Command.stop(1.0)
    # The next good cycle starts from rest again: one period of acceleration at most.
    out = controller.step(plan_of(EAST), START, C, 1.1, DT)
    assert out.decision.leaf is Leaf.RUNNING
    assert out.command.v <= controller.limits.max_accel * DT + 1e-12


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@settings(max_examples=300, deadline=None)
@given(c=HOSTILE, x=HOSTILE, y=HOSTILE, yaw=HOSTILE, scale=HOSTILE, dt=HOSTILE)
def test_no_input_makes_a_bad_command(c: float, x: float, y: float, yaw: float, scale: float, dt: float) -> None:
    """Whatever the gain, pose, period and field values (scaled by anything), the command is finite and in limits;
    a fault is always a stop."""
    controller = Controller(SCENE)
    with np.errstate(all="ignore"):
        plan = plan_of(EAST * scale)
    for k in range(3):
        out = controller.step(plan, Pose2D(x, y, yaw), c, k * 0.1, dt)
        assert_safe(controller, out.command)
        if out.decision.leaf is Leaf.FAULT:
            assert out.command == Command.stop(k * 0.1) and out.decision.reason


@settings(max_examples=100, deadline=None)
@given(
    c=st.floats(0.05, 1.5),
    x=st.floats(0.0, NX * SCENE.grid.resolution, exclude_max=True),
    y=st.floats(0.0, NY * SCENE.grid.resolution, exclude_max=True),
    yaw=st.floats(-10.0, 10.0),
)
def test_sane_inputs_never_fault(c: float, x: float, y: float, yaw: float) -> None:
    """The guard does not fire on a valid plan, gain and pose anywhere on the map."""
    controller = Controller(SCENE)
    out = controller.step(plan_of(EAST), Pose2D(x, y, yaw), c, 0.0, DT)
    assert out.decision.leaf is not Leaf.FAULT, out.decision.reason
    assert_safe(controller, out.command)


def test_the_scene_fixture_is_the_paper_room() -> None:
    assert isinstance(SCENE, Scene) and SCENE.grid.shape == EAST.shape


@functools.cache
def real_plan(ordering: Ordering) -> Plan:
    """The planner's plan for the paper room's first waypoint, the robot at its start (solved once per ordering)."""
    settings_ = apply_settings(SCENE.planner, {"ordering": ordering})
    return Planner(SCENE).step(SCENE.subject.waypoints[0], SCENE.robot.start, SCENE.obstacle_mask(), settings_, 0.0)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@settings(max_examples=200, deadline=None)
@given(
    ordering=st.sampled_from(list(Ordering)),
    c=st.one_of(HOSTILE, st.integers(), st.text(max_size=3), st.booleans()),
    x=st.one_of(HOSTILE, st.floats(0.0, 6.3)),
    y=st.one_of(HOSTILE, st.floats(0.0, 6.3)),
    yaw=HOSTILE,
)
def test_settings_to_command_never_gives_a_bad_command(
    ordering: Ordering, c: object, x: float, y: float, yaw: float
) -> None:
    """The command path from a settings change to the base: a refused change keeps the valid gain, and whatever
    reaches the controller, the command is finite and inside the limits."""
    spec = SCENE.planner
    try:
        spec = apply_settings(spec, {"c": c})
    except SettingsError:
        pass
    controller = Controller(SCENE)
    for k in range(3):
        out = controller.step(real_plan(ordering), Pose2D(x, y, yaw), spec.c, k * DT, DT)
        assert_safe(controller, out.command)
        # The only faults here are poses that are not finite or more than a map size (6.3 m) off the map.
        near = all(math.isfinite(v) and -6.3 <= v <= 12.6 for v in (x, y))
        assert (out.decision.leaf is Leaf.FAULT) == (not near or not math.isfinite(yaw)), out.decision.reason
