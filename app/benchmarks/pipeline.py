"""Benchmark of the planning stage on the plans of a real run, and of one control cycle, on each shipped scene.

A headless run (ideal bearings, simulated clock, seed 0) records what every planning cycle was given: the target
estimate, the robot's position, the map and the settings. That trace is then replayed twice in the same process:

* **warm**: one planner for the whole trace, as the pipeline runs it (caches and warm starts carry over);
* **cold**: a fresh planner for every plan, the anchor (every third plan of the trace, to keep the run short).

Each replay runs several times and every plan keeps its fastest time (the machine is shared). Both report mean and p95
in milliseconds, and the warm figures come with their ratio to the cold ones. The control cycle is timed on the last
plan of the trace.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from app.headless import run_headless
from app.observations import Observations
from app.pipeline import Pipeline
from app.warmup import warmup
from core.controller import Controller
from core.messages import Pose2D
from core.planner import Planner
from core.scene import PlannerSpec, Scene, load_scene
from drivers.sim.world import SimWorld

SCENES = ("paper_room", "l_room", "two_rooms", "office")

# Simulated seconds recorded per scene: the subject walks for the first 12-25 s, so a trace holds both phases.
DURATION_S = 40.0
QUICK_DURATION_S = 12.0
COLD_EVERY = 3
# Replays of the trace; every plan keeps its fastest time. More in a full run, whose figures go in the README.
REPEATS, QUICK_REPEATS = 5, 2


@dataclass(frozen=True, slots=True)
class PlanInput:
    """What one planning cycle was given at ``stamp`` (s): target and robot (world m), map (bool (ny, nx)), settings."""

    stamp: float
    target: tuple[float, float]
    robot_xy: tuple[float, float]
    occupied: np.ndarray
    settings: PlannerSpec


def record_plans(scene: Scene, duration: float) -> list[PlanInput]:
    """The inputs of every planning cycle of a headless run of ``scene`` (ideal bearings, seed 0)."""
    trace: list[PlanInput] = []

    def on_cycle(pipeline: Pipeline, world: SimWorld) -> None:
        plan, pose = pipeline.latest_plan, pipeline.pose
        # A control cycle that also planned leaves a new plan; the robot has not moved since it was made.
        if plan is not None and pose is not None and (not trace or plan.stamp > trace[-1].stamp):
            trace.append(PlanInput(plan.stamp, plan.target, (pose.x, pose.y), pipeline.occupied, pipeline.settings))

    run_headless(scene, duration=duration, seed=0, progress=False, on_cycle=on_cycle,
                 observations=Observations.SIMULATED)
    return trace


def replay_ms(scene: Scene, trace: list[PlanInput], fresh: bool, repeats: int) -> np.ndarray:
    """Wall time (ms) of each plan of ``trace``: one planner throughout, or a new one per plan (``fresh``).

    The trace is replayed ``repeats`` times, each time from a new planner, and each plan keeps its fastest time, so
    the figures are the planner's cost and not the load of other processes on the machine.
    """
    best = np.full(len(trace), np.inf)
    for _ in range(repeats):
        planner = Planner(scene)
        for k, step in enumerate(trace):
            if fresh:
                planner = Planner(scene)
            t0 = time.perf_counter()
            planner.step(step.target, step.robot_xy, step.occupied, step.settings, 0.0)
            best[k] = min(best[k], time.perf_counter() - t0)
    return best * 1e3


def _control_ms(scene: Scene, step: PlanInput, repeats: int) -> float:
    plan = Planner(scene).step(step.target, step.robot_xy, step.occupied, step.settings, 0.0)
    controller = Controller(scene)
    pose = Pose2D(step.robot_xy[0], step.robot_xy[1], scene.robot.yaw)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        controller.step(plan, pose, step.settings.c, 0.0, 0.1)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def run(quick: bool = False) -> list[dict]:
    warmup()
    results = []
    for name in SCENES[:2] if quick else SCENES:
        scene = load_scene(name)
        trace = record_plans(scene, QUICK_DURATION_S if quick else DURATION_S)
        repeats = QUICK_REPEATS if quick else REPEATS
        warm = replay_ms(scene, trace, fresh=False, repeats=repeats)
        cold = replay_ms(scene, trace[::COLD_EVERY], fresh=True, repeats=repeats)
        cells = int(np.prod(scene.grid.shape))
        common = {"cells": cells, "plans": len(trace)}
        for stat, warm_ms, cold_ms in (
            ("mean", float(warm.mean()), float(cold.mean())),
            ("p95", float(np.percentile(warm, 95)), float(np.percentile(cold, 95))),
        ):
            results += [
                {"name": f"plan warm {stat} {name}", "value": warm_ms, "unit": "ms", **common,
                 "ratio_vs_cold": round(warm_ms / cold_ms, 3)},
                {"name": f"plan cold {stat} {name}", "value": cold_ms, "unit": "ms", **common,
                 "cold_plans": len(cold)},
            ]
        results.append({"name": f"control cycle {name}", "value": _control_ms(scene, trace[-1], 20), "unit": "ms",
                        "cells": cells})
    return results
