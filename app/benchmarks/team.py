"""Benchmark of the team's planning round on the plans of a real run of ``two_teams``.

A ``viewpoint team`` run (simulated bearings, seed 0) records what every planning cycle was given: the target and
every robot's pose. The trace is replayed in the same process, as the run plans, by

* **team**: one ``core.team.TeamPlanner`` for the whole trace (both robots, a round per cycle);
* **singles**: one ``core.planner.Planner`` per robot (each robot as if it were alone with the cameras' first),
  the anchor: the sum of the two is what planning both robots costs without the team's κₙ field and discs.

Each replay runs several times and every round keeps its fastest time (the machine is shared). The team's figures
come with their ratio to the singles'.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from app.pipeline import Pipeline
from app.team_headless import run_team
from app.warmup import warmup
from core.planner import Planner
from core.scene import Scene, load_scene
from core.team import TeamPlanner
from drivers.sim.world import SimWorld

SCENE = "two_teams"
DURATION_S, QUICK_DURATION_S = 40.0, 8.0
REPEATS, QUICK_REPEATS = 5, 2


@dataclass(frozen=True, slots=True)
class RoundInput:
    """One planning cycle's input: target (world m), the robots' positions (world m), the map (bool (ny, nx))."""

    target: tuple[float, float]
    positions: tuple[tuple[float, float], ...]
    occupied: np.ndarray


def record_rounds(scene: Scene, duration: float) -> list[RoundInput]:
    """The input of every planning round of a ``viewpoint team`` run of ``scene`` (simulated bearings, seed 0)."""
    trace: list[RoundInput] = []
    last = [-1.0]

    def on_cycle(pipeline: Pipeline, world: SimWorld) -> None:
        plan = pipeline.team_plan
        # A control cycle that also planned leaves a new round; the robots have not moved since it was made.
        if plan is not None and plan.stamp > last[0]:
            last[0] = plan.stamp
            positions = tuple((p.x, p.y) for p in pipeline.poses if p is not None)
            trace.append(RoundInput(plan.target, positions, pipeline.occupied))

    run_team(scene, duration, 0, on_cycle=on_cycle)
    return trace


def replay_ms(scene: Scene, trace: list[RoundInput], team: bool, repeats: int) -> np.ndarray:
    """Wall time (ms) of each round of ``trace``: the team planner's, or the sum of one single planner per robot."""
    best = np.full(len(trace), np.inf)
    for _ in range(repeats):
        if team:
            planner = TeamPlanner(scene)
        else:
            singles = [Planner(replace(scene, robot=r)) for r in scene.robots]
        for k, step in enumerate(trace):
            t0 = time.perf_counter()
            if team:
                planner.step(step.target, step.positions, step.occupied, scene.planner, 0.0)
            else:
                for single, xy in zip(singles, step.positions, strict=True):
                    single.step(step.target, xy, step.occupied, scene.planner, 0.0)
            best[k] = min(best[k], time.perf_counter() - t0)
    return best * 1e3


def run(quick: bool = False) -> list[dict]:
    warmup()
    scene = load_scene(SCENE)
    trace = record_rounds(scene, QUICK_DURATION_S if quick else DURATION_S)
    repeats = QUICK_REPEATS if quick else REPEATS
    team = replay_ms(scene, trace, team=True, repeats=repeats)
    singles = replay_ms(scene, trace, team=False, repeats=repeats)
    common = {"robots": len(scene.robots), "cameras": len(scene.cameras), "rounds": len(trace)}
    results = []
    for stat, team_ms, singles_ms in (
        ("mean", float(team.mean()), float(singles.mean())),
        ("p95", float(np.percentile(team, 95)), float(np.percentile(singles, 95))),
    ):
        results += [
            {"name": f"team round {stat} {SCENE}", "value": team_ms, "unit": "ms", **common,
             "ratio_vs_singles": round(team_ms / singles_ms, 3)},
            {"name": f"single plans {stat} {SCENE}", "value": singles_ms, "unit": "ms", **common},
        ]
    return results
