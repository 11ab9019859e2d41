"""A headless run of a team: every robot and every stationary camera of a scene, on a simulated clock.

The loop is the headless runner's (physics at ``simulation.physics_rate_hz``, sensing and control at
``planner.control_rate_hz``, planning at ``planner.plan_rate_hz``), with the team's stages in place of the
single-robot pipeline's: every camera's simulated bearing (true bearing plus Gaussian noise, none without line of
sight) goes to ``TrackingEstimator.step_all``; ``core.team.TeamPlanner`` plans every robot per plan cycle and
``core.team.TeamController`` commands them. Each robot is a ``drivers.sim.world.SimWorld`` of its own (walls and the
person halt it); contact between robots is judged here, on the footprints' circumscribed discs, which touch before
the footprints do (so ``collisions`` counts at least every real one).

It is deterministic for a seed. It does not yet run the vision stage, scripted events or the console: those are
the single-robot pipeline's, and joining them is the integration left (see the README).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from app.warmup import warmup
from core.angles import wrap_angle
from core.errors import ViewpointError
from core.estimator import TrackerConfig, TrackingEstimator
from core.fusion import kappa_n
from core.geometry import NoFix, bearing
from core.limits import CLI_LIMITS
from core.messages import Bearing, Pose2D, TargetState
from core.scene import Scene
from core.team import TeamController, TeamPlan, TeamPlanner, contact_distance, team_kappa_n
from core.visibility import line_of_sight
from drivers.sim.world import SimWorld


def with_robots(scene: Scene, names: Sequence[str]) -> Scene:
    """``scene`` with only the robots called ``names`` (in that order); cameras unchanged. A one-line
    ViewpointError names an unknown or repeated robot."""
    by_name = {r.name: r for r in scene.robots}
    if not names:
        raise ViewpointError("robots: name at least one robot")
    for name in names:
        if name not in by_name:
            raise ViewpointError(f"robots: {name!r} is not a robot of {scene.name} (robots: {', '.join(by_name)})")
    if len(set(names)) != len(names):
        raise ViewpointError(f"robots: a robot is named twice in {list(names)}")
    chosen = tuple(by_name[n] for n in names)
    return replace(scene, robot=chosen[0], extra_robots=chosen[1:])


def run_team_against_alone(scene: Scene, duration: float = 60.0, seed: int = 0) -> dict:
    """``run_team`` of the whole team, plus ``alone``: for each robot, the same run with that robot only (every
    camera kept), its final κₙ and visible fraction. ``better_than_alone`` is whether the team's final κₙ is below
    every one of theirs."""
    summary = run_team(scene, duration, seed)
    alone = {}
    for robot in scene.robots:
        single = run_team(with_robots(scene, [robot.name]), duration, seed)
        alone[robot.name] = {key: single[key] for key in ("kappa_n_final", "visible_fraction", "collisions")}
    team = summary["kappa_n_final"]
    finals = [a["kappa_n_final"] for a in alone.values()]
    summary["alone"] = alone
    summary["better_than_alone"] = team is not None and all(k is None or team < k for k in finals)
    return summary


@dataclass
class _Tally:
    """What a run counts, per control cycle once the person has been fixed, and per physics step."""

    cycles: int = 0
    seen: np.ndarray | None = None  # (robots,) cycles in which each robot's camera sees the person
    kappa_team: list[float] | None = None
    kappa_pair: list[float] | None = None
    contacts: int = 0
    touching: frozenset[tuple[int, int]] = frozenset()
    min_gap: float = math.inf
    guard_stops: int = 0
    leaves: list[dict[str, int]] | None = None  # per robot: decision-tree leaf -> control cycles


def _best_pair_kappa(observers: list[tuple[float, float]], target: tuple[float, float]) -> float | None:
    """The lowest κ (m²/rad²) of any two of ``observers`` (world m) for ``target``, or None if no pair has a fix."""
    best = None
    for pair in itertools.combinations(observers, 2):
        try:
            k = kappa_n(list(pair), target)
        except NoFix:
            continue
        best = k if best is None else min(best, k)
    return best


#: Called after every planning cycle with the target planned for (world m, None: nothing planned), the robots'
#: poses and the map (bool (ny, nx)), for benchmarks that replay a run's planning.
OnPlan = Callable[[tuple[float, float] | None, list[Pose2D], np.ndarray], None]


def run_team(scene: Scene, duration: float = 60.0, seed: int = 0, on_plan: OnPlan | None = None) -> dict:
    """Run every robot of ``scene`` for ``duration`` s of simulated time; returns the summary (see the README).

    Raises a one-line ViewpointError when ``duration`` or ``seed`` is outside ``core.limits.CLI_LIMITS``.
    """
    for name, value in (("duration", duration), ("seed", seed)):
        problem = CLI_LIMITS[name].problem(value)
        if problem is not None:
            raise ViewpointError(f"{name}: {problem}")
    warmup()
    robots = scene.robots
    worlds = [SimWorld(replace(scene, robot=r)) for r in robots]
    occupied = worlds[0].occupied
    rng = np.random.default_rng(seed)
    estimator = TrackingEstimator(scene.grid, TrackerConfig(person_radius=scene.subject.radius))
    planner = TeamPlanner(scene)
    controller = TeamController(scene)
    settings = scene.planner
    physics_dt = 1.0 / scene.simulation.physics_rate_hz
    control_dt = 1.0 / settings.control_rate_hz
    plan_dt = 1.0 / settings.plan_rate_hz
    tally = _Tally(seen=np.zeros(len(robots)), kappa_team=[], kappa_pair=[], leaves=[{} for _ in robots])
    plan: TeamPlan | None = None
    next_control = next_plan = 0.0
    fixed = False
    steps = int(round(duration / physics_dt))
    eps = 1e-9
    for step in range(steps + 1):
        now = step * physics_dt
        if now + eps >= next_control:
            poses = [w.pose for w in worlds]
            subject = worlds[0].subject_position()
            estimate = estimator.step_all(_observe(scene, poses, subject, occupied, rng, now), now, occupied)
            if now + eps >= next_plan:
                usable = estimate.position is not None and estimate.state in (TargetState.OK, TargetState.PREDICTED)
                target = estimate.position if usable else None
                plan = None if target is None else planner.step(target, [(p.x, p.y) for p in poses], occupied,
                                                                settings, now)
                if on_plan is not None:
                    on_plan(target, poses, occupied)
                next_plan += plan_dt
            control = controller.step(plan, poses, settings.c, now, control_dt)
            for world, out in zip(worlds, control.outputs, strict=True):
                world.set_command(out.command)
            tally.guard_stops += sum(1 for why in control.guarded if why)
            assert tally.leaves is not None
            for counts, out in zip(tally.leaves, control.outputs, strict=True):
                counts[out.decision.leaf.value] = counts.get(out.decision.leaf.value, 0) + 1
            fixed = fixed or estimate.state is TargetState.OK
            if fixed:
                _count(tally, scene, poses, subject, occupied)
            next_control += control_dt
        if step == steps:
            break
        for world in worlds:
            world.step(physics_dt)
        _contacts(tally, scene, [w.pose for w in worlds])
    return _summary(scene, duration, seed, worlds, tally, planner)


def _observe(
    scene: Scene, poses: list[Pose2D], subject: tuple[float, float], occupied: np.ndarray,
    rng: np.random.Generator, now: float,
) -> list[Bearing]:
    """This cycle's bearings: every stationary camera's, then every robot's (from its true position), each the
    true bearing plus N(0, σ²) noise, σ = ``simulation.bearing_noise``; a camera without line of sight has none."""
    noise = scene.simulation.bearing_noise
    origins = [(c.name, c.position) for c in scene.cameras]
    origins += [(r.name, (p.x, p.y)) for r, p in zip(scene.robots, poses, strict=True)]
    out = []
    for name, origin in origins:
        if line_of_sight(occupied, scene.grid, origin, subject):
            b = bearing(origin, subject) + (float(rng.normal(0.0, noise)) if noise > 0.0 else 0.0)
            out.append(Bearing(name, origin, float(wrap_angle(b)), now))
    return out


def _count(tally: _Tally, scene: Scene, poses: list[Pose2D], subject: tuple[float, float],
           occupied: np.ndarray) -> None:
    assert tally.seen is not None and tally.kappa_team is not None and tally.kappa_pair is not None
    tally.cycles += 1
    for k, p in enumerate(poses):
        tally.seen[k] += line_of_sight(occupied, scene.grid, (p.x, p.y), subject)
    positions = [(p.x, p.y) for p in poses]
    team = team_kappa_n(scene, positions, subject)
    pair = _best_pair_kappa([c.position for c in scene.cameras] + positions, subject)
    if team is not None and pair is not None:
        tally.kappa_team.append(team)
        tally.kappa_pair.append(pair)


def _contacts(tally: _Tally, scene: Scene, poses: list[Pose2D]) -> None:
    """Count robot-robot contacts (circumscribed discs touching: a new pair in contact is one collision)."""
    touching = set()
    for (i, a), (j, b) in itertools.combinations(enumerate(poses), 2):
        gap = math.hypot(a.x - b.x, a.y - b.y) - contact_distance(scene.robots[i], scene.robots[j])
        tally.min_gap = min(tally.min_gap, gap)
        if gap <= 0.0:
            touching.add((i, j))
    tally.contacts += len(touching - tally.touching)
    tally.touching = frozenset(touching)


def _summary(scene: Scene, duration: float, seed: int, worlds: list[SimWorld], tally: _Tally,
             planner: TeamPlanner) -> dict:
    assert tally.seen is not None and tally.kappa_team is not None and tally.kappa_pair is not None
    subject = worlds[0].subject_position()
    final = [(w.pose.x, w.pose.y) for w in worlds]
    cycles = max(tally.cycles, 1)
    team_final = team_kappa_n(scene, final, subject)
    pair_final = _best_pair_kappa([c.position for c in scene.cameras] + final, subject)

    def rounded(x: float | None, digits: int = 4) -> float | None:
        return None if x is None or not math.isfinite(x) else round(x, digits)

    return {
        "scene": scene.name,
        "duration_s": duration,
        "seed": seed,
        "robots": [r.name for r in scene.robots],
        "cameras": [c.name for c in scene.cameras],
        "collisions": tally.contacts + sum(w.bumps for w in worlds),
        "robot_contacts": tally.contacts,
        "wall_bumps": sum(w.bumps for w in worlds),
        "min_robot_gap_m": rounded(tally.min_gap if len(worlds) > 1 else None),
        "guard_stops": tally.guard_stops,
        "visible_fraction": rounded(float(tally.seen.mean()) / cycles),
        "visible_fraction_by_robot": {r.name: rounded(float(s) / cycles) for r, s in zip(scene.robots, tally.seen,
                                                                                        strict=True)},
        "kappa_n_final": rounded(team_final),
        "best_pair_kappa_final": rounded(pair_final),
        "kappa_n_mean": rounded(float(np.mean(tally.kappa_team)) if tally.kappa_team else None),
        "best_pair_kappa_mean": rounded(float(np.mean(tally.kappa_pair)) if tally.kappa_pair else None),
        "final_robots_m": {r.name: [round(x, 3), round(y, 3)] for r, (x, y) in zip(scene.robots, final,
                                                                                  strict=True)},
        "final_viewpoints_m": None if planner.viewpoints is None else
        {r.name: [round(x, 3), round(y, 3)] for r, (x, y) in zip(scene.robots, planner.viewpoints, strict=True)},
        "final_subject_m": [round(subject[0], 3), round(subject[1], 3)],
        "tracked_cycles": tally.cycles,
        "leaves": {r.name: counts for r, counts in zip(scene.robots, tally.leaves or [], strict=True)},
    }
