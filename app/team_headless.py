"""``viewpoint team``: a front end to the headless runner for a scene's team, and the team-against-alone comparison.

The loop is ``app.headless.run_headless``'s (the one pipeline: every stationary camera's bearing fused, a
``core.team.TeamPlanner`` round per plan cycle, a ``core.team.TeamController`` cycle per control cycle); this module
chooses robots, runs it and reports its team figures (``app.metrics.TeamTally``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

from app.headless import run_headless
from app.pipeline import Pipeline
from core.errors import ViewpointError
from core.scene import Scene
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


def run_team(
    scene: Scene, duration: float = 60.0, seed: int = 0,
    on_cycle: Callable[[Pipeline, SimWorld], None] | None = None,
) -> dict:
    """A headless run of every robot and camera of ``scene`` (simulated bearings, not recorded) for ``duration`` s
    of simulated time; returns its team figures (``TeamTally.summary``) with the scene, duration and seed.

    Raises a one-line ViewpointError when ``duration`` or ``seed`` is outside ``core.limits.CLI_LIMITS``.
    """
    summary = run_headless(scene, duration, seed, progress=False, on_cycle=on_cycle, team_summary=True)
    return {"scene": scene.name, "duration_s": duration, "seed": seed} | summary["team"]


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
