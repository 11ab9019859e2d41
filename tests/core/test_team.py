"""Team planning (core.team): a team of one is the single planner, the others are obstacles and their viewpoints are
taken, κₙ over everyone, the best-response round, the separation guard, and a closed loop that never collides."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from core.fusion import kappa_n_field
from core.grid import GOAL
from core.messages import Command, Pose2D
from core.planner import Planner, PlannerInputError
from core.scene import CameraSpec, Obstacle, RobotSpec, Scene, TeamSpec, load_scene
from core.team import (
    Neighbour,
    TeamController,
    TeamPlanner,
    contact_distance,
    plan_viewpoint,
    separation_guard,
    stopping_point,
    team_kappa_n,
)
from core.visibility import line_of_sight

TEAMS = load_scene("two_teams")
TARGET = (6.0, 6.0)


def positions(scene: Scene) -> list[tuple[float, float]]:
    return [r.start for r in scene.robots]


def test_a_team_of_one_plans_exactly_as_the_single_planner():
    scene = load_scene("paper_room")
    occupied = scene.obstacle_mask()
    single = Planner(scene).step((3.0, 4.5), scene.robot.start, occupied, scene.planner, 0.0)
    team = TeamPlanner(scene).step((3.0, 4.5), [scene.robot.start], occupied, scene.planner, 0.0)
    (plan,) = team.plans
    assert np.array_equal(plan.kappa, single.kappa) and np.array_equal(plan.cspace, single.cspace)
    for a, b in zip(plan.objectives, single.objectives, strict=True):
        assert a.name == b.name and np.array_equal(a.labels, b.labels)
        assert np.allclose(a.v, b.v, atol=1e-12)


def test_the_other_robot_is_a_hard_obstacle_and_its_viewpoint_is_taken():
    occupied = TEAMS.obstacle_mask()
    team = TeamPlanner(TEAMS).step(TARGET, positions(TEAMS), occupied, TEAMS.planner, 0.0)
    a, b = TEAMS.robots
    gap = TEAMS.team.keep_apart(a, b)
    grid = TEAMS.grid
    xs, ys = grid.cell_centers()
    near_b = np.hypot(xs - b.start[0], ys - b.start[1]) < gap
    assert team.plans[0].cspace[near_b].all()
    ix, iy = grid.world_to_cell(a.start)
    assert not team.plans[0].cspace[iy, ix]
    # Viewpoints of one round are kept apart (up to half a cell: a viewpoint may be a robot's own position).
    va, vb = team.viewpoints
    assert math.dist(va, vb) >= gap - grid.resolution * math.sqrt(0.5)
    for plan in team.plans:
        final = plan.subordinate_within if plan.subordinate_within is not None else plan.dominant
        assert (final.labels == GOAL).any()


def test_each_robot_plans_on_kappa_n_over_the_cameras_and_the_others_held_viewpoint():
    occupied = TEAMS.obstacle_mask()
    planner = TeamPlanner(TEAMS)
    team = planner.step(TARGET, positions(TEAMS), occupied, TEAMS.planner, 0.0)
    cams = [c.position for c in TEAMS.cameras]
    # Robot 1 planned after robot 0 chose: its field holds robot 0 at its new viewpoint.
    expected, valid = kappa_n_field(TEAMS.grid, [*cams, team.viewpoints[0]], TARGET)
    plan = team.plans[1]
    assert np.allclose(plan.kappa, expected, rtol=1e-12)
    assert not (plan.kappa_valid & ~valid).any()
    assert team.kappa_n == pytest.approx(team_kappa_n(TEAMS, team.viewpoints, TARGET))


def test_best_response_rounds_never_raise_the_teams_kappa_n_in_an_open_room():
    """With the target, the map and the robots still, each round is a sequential best response on a common cost."""
    open_room = replace(TEAMS, obstacles=())
    planner = TeamPlanner(open_room)
    occupied = open_room.obstacle_mask()
    spots = [(2.0, 2.0), (8.0, 2.5)]
    values = [planner.step(TARGET, spots, occupied, open_room.planner, float(i)).kappa_n for i in range(4)]
    assert all(v is not None for v in values)
    assert all(later <= earlier * (1 + 1e-12) for earlier, later in itertools.pairwise(values))
    # Two robots placed by the round condition the fix better than the two cameras with either robot's viewpoint.
    final = planner.viewpoints
    assert final is not None
    for k in range(2):
        alone = team_kappa_n(replace(open_room, extra_robots=()), [final[k]], TARGET)
        assert values[-1] < alone


def test_plan_viewpoint_is_the_robots_position_once_it_is_at_a_goal():
    occupied = TEAMS.obstacle_mask()
    team = TeamPlanner(TEAMS).step(TARGET, positions(TEAMS), occupied, TEAMS.planner, 0.0)
    plan = team.plans[0]
    final = plan.subordinate_within if plan.subordinate_within is not None else plan.dominant
    iy, ix = np.argwhere(final.labels == GOAL)[0]
    at_goal = tuple(float(v) for v in TEAMS.grid.cell_center(int(ix), int(iy)))
    assert plan_viewpoint(plan, TEAMS.grid, at_goal) == at_goal
    best = plan_viewpoint(plan, TEAMS.grid, (0.3, 0.3))
    goals = (final.labels == GOAL) & plan.kappa_valid
    assert plan.kappa[TEAMS.grid.world_to_cell(best)[::-1]] == pytest.approx(plan.kappa[goals].min())


def test_team_planner_refuses_bad_positions():
    planner = TeamPlanner(TEAMS)
    occupied = TEAMS.obstacle_mask()
    with pytest.raises(PlannerInputError, match="2 robots need 2 positions, got 1"):
        planner.step(TARGET, [(1.0, 1.0)], occupied, TEAMS.planner, 0.0)
    with pytest.raises(PlannerInputError, match=r"positions\[1\] must be finite"):
        planner.step(TARGET, [(2.0, 1.5), (math.nan, 1.0)], occupied, TEAMS.planner, 0.0)
    with pytest.raises(PlannerInputError, match="target must be finite"):
        planner.step((math.inf, 1.0), positions(TEAMS), occupied, TEAMS.planner, 0.0)
    with pytest.raises(PlannerInputError, match="two numbers"):
        planner.step(TARGET, [(2.0, 1.5), "here"], occupied, TEAMS.planner, 0.0)  # type: ignore[list-item]
    with pytest.raises(PlannerInputError, match="occupied must be bool"):
        planner.step(TARGET, positions(TEAMS), occupied.astype(np.uint8), TEAMS.planner, 0.0)


def test_keep_clear_of_the_wrong_shape_is_refused():
    scene = load_scene("paper_room")
    with pytest.raises(PlannerInputError, match="keep_clear must be bool"):
        Planner(scene).step((3.0, 4.5), scene.robot.start, scene.obstacle_mask(), scene.planner, 0.0,
                            keep_clear=np.zeros((3, 3), dtype=bool))


def test_an_observer_standing_on_the_target_is_left_out_not_a_crash():
    occupied = TEAMS.obstacle_mask()
    planner = TeamPlanner(TEAMS)
    spot = TEAMS.robots[1].start
    planner.viewpoints = (TEAMS.robots[0].start, spot)  # robot 1 held exactly where the person is
    team = planner.step(spot, positions(TEAMS), occupied, TEAMS.planner, 0.0)
    assert np.isfinite(team.plans[0].kappa).all()
    assert team.plans[0].kappa_valid.any()


# ---- the guard


ROBOT = RobotSpec(start=(0.0, 0.0), footprint=(0.6, 0.5), max_accel=1.0, name="me")
OTHER = RobotSpec(start=(0.0, 0.0), footprint=(0.6, 0.5), max_accel=1.0, name="you")
TEAM = TeamSpec(margin=0.4)


def test_stopping_point_and_contact_distance():
    assert stopping_point(Pose2D(1.0, 2.0, 0.0), 0.5, 0.1, 1.0) == pytest.approx((1.0 + 0.05 + 0.125, 2.0))
    assert stopping_point(Pose2D(0.0, 0.0, math.pi / 2), -0.5, 0.1, 1.0) == pytest.approx((0.0, -0.175))
    assert contact_distance(ROBOT, OTHER) == pytest.approx(math.hypot(0.6, 0.5))


def test_guard_stops_an_approach_keeps_the_turn_and_says_why():
    other = Neighbour(Pose2D(1.0, 0.0, math.pi), 0.0, OTHER)  # stop at 0.12 m: 0.88 m, under 0.78 + 0.2
    command, why = separation_guard(Pose2D(0.0, 0.0, 0.0), Command(0.4, 0.3, 5.0), ROBOT, [other], TEAM, 0.1)
    assert command == Command(0.0, 0.3, 5.0)
    assert why.startswith("you would be")


def test_guard_lets_a_robot_back_away_or_pass_at_a_distance():
    other = Neighbour(Pose2D(1.0, 0.0, 0.0), 0.0, OTHER)
    away = Command(-0.4, 0.0, 0.0)
    assert separation_guard(Pose2D(0.0, 0.0, 0.0), away, ROBOT, [other], TEAM, 0.1) == (away, "")
    far = Neighbour(Pose2D(5.0, 0.0, 0.0), 0.0, OTHER)
    ahead = Command(0.6, 0.0, 0.0)
    assert separation_guard(Pose2D(0.0, 0.0, 0.0), ahead, ROBOT, [far], TEAM, 0.1) == (ahead, "")


def test_guard_counts_the_others_motion_too():
    """Both drive at each other from 1.4 m: one stopping point alone is clear (1.16 m), both are not (0.92 m)."""
    me, you = Pose2D(0.0, 0.0, 0.0), Pose2D(1.4, 0.0, math.pi)
    still = Neighbour(you, 0.0, OTHER)
    coming = Neighbour(you, 0.6, OTHER)
    go = Command(0.6, 0.0, 0.0)
    assert separation_guard(me, go, ROBOT, [still], TEAM, 0.1)[1] == ""
    assert separation_guard(me, go, ROBOT, [coming], TEAM, 0.1)[1] != ""


# ---- a closed loop in core: unicycle kinematics, no simulator


def closed_loop(scene: Scene, target: tuple[float, float], seconds: float = 25.0, plan_every: int = 2):
    """Plan every ``plan_every`` control cycles and control at 10 Hz; integrate each base's (v, omega) exactly as
    commanded (no slip). Returns the smallest centre gap minus contact distance (m) over the run and the final
    positions."""
    planner, controller = TeamPlanner(scene), TeamController(scene)
    poses = [Pose2D(r.start[0], r.start[1], r.yaw) for r in scene.robots]
    occupied = scene.obstacle_mask()
    dt, plan, min_gap = 0.1, None, math.inf
    for cycle in range(int(seconds / dt)):
        now = cycle * dt
        if cycle % plan_every == 0:  # 5 Hz by default: plans up to 0.2 s old when the commands use them
            plan = planner.step(target, [(p.x, p.y) for p in poses], occupied, scene.planner, now)
        control = controller.step(plan, poses, scene.planner.c, now, dt)
        moved = []
        for pose, out in zip(poses, control.outputs, strict=True):
            v, w = out.command.v, out.command.omega
            moved.append(Pose2D(pose.x + v * dt * math.cos(pose.yaw), pose.y + v * dt * math.sin(pose.yaw),
                                pose.yaw + w * dt))
        poses = moved
        if len(poses) == 2:
            gap = math.dist((poses[0].x, poses[0].y), (poses[1].x, poses[1].y))
            min_gap = min(min_gap, gap - contact_distance(*scene.robots))
    return min_gap, [(p.x, p.y) for p in poses]


@pytest.mark.parametrize("target", [(6.0, 6.0), (5.0, 2.5), (2.5, 4.5)])
def test_two_robots_never_touch_and_end_better_conditioned_than_either_alone(target):
    min_gap, final = closed_loop(TEAMS, target)
    assert min_gap > 0.0
    together = team_kappa_n(TEAMS, final, target)
    assert together is not None
    for k in range(2):
        single = replace(TEAMS, robot=TEAMS.robots[k], extra_robots=())
        _, (alone,) = closed_loop(single, target)
        alone_kappa = team_kappa_n(single, [alone], target)
        assert alone_kappa is not None and together < alone_kappa


def test_two_robots_drawn_to_one_narrow_view_keep_apart():
    """The person stands behind a 0.6 m slot: only a thin cone below it sees them, and both robots head for it.

    Measured with the team's protections removed (no keep-clear discs, no taken viewpoints, no guard): the robots'
    circumscribed discs overlap by 0.36 m. With them the gap stays above 0.9 m."""
    slot = (Obstacle("west wall", rect=(2.0, 5.0, 4.7, 8.0)), Obstacle("east wall", rect=(5.3, 5.0, 8.0, 8.0)))
    scene = replace(
        TEAMS,
        obstacles=slot,
        camera=CameraSpec((5.0, 0.5), name="south"),
        extra_cameras=(),
        robot=replace(TEAMS.robots[0], start=(2.0, 2.0)),
        extra_robots=(replace(TEAMS.robots[1], start=(8.0, 2.0)),),
    )
    min_gap, final = closed_loop(scene, (5.0, 7.5))
    assert min_gap > 0.5
    assert all(line_of_sight(scene.obstacle_mask(), scene.grid, p, (5.0, 7.5)) for p in final[:1])
    # Plans made once at the start and never again: the held viewpoints and the guard still keep them apart.
    frozen_gap, _ = closed_loop(scene, (5.0, 7.5), plan_every=10**6)
    assert frozen_gap > 0.0
