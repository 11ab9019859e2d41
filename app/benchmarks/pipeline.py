"""Benchmark of the planning stage on the plans of a real run, and of one control cycle, on each shipped scene.

A headless run (ideal bearings, simulated clock, seed 0) records what every planning cycle was given: the target
estimate, the robot's position, the map and the settings. That trace is then replayed twice in the same process:

* **warm**: one planner for the whole trace, as the pipeline runs it (caches and warm starts carry over);
* **cold**: a fresh planner for every plan, the anchor (every third plan of the trace, to keep the run short).

Each replay runs several times and every plan keeps its fastest time (the machine is shared). Both report mean and p95
in milliseconds, and the warm figures come with their ratio to the cold ones. The control cycle is timed on the last
plan of the trace.

**The control cycle with vision** is a headless run with rendered cameras (seed 0) in which every stage call is timed in
CPU time (``time.process_time``: the load of other processes on the shared machine does not count, OpenCV's worker
threads do): a cycle's time is its sense + plan (when it plans, at the plan rate) + control, the figure the issue
bounds. It is reported with its breakdown (per-stage mean and p95, and each stage's share of the total).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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
# The headless runs with vision whose control cycles are timed (scene, simulated seconds), full and quick.
VISION_RUNS = (("paper_room", 30.0), ("office", 30.0))
QUICK_VISION_RUNS = (("paper_room", 6.0),)
STAGES = ("sense", "plan", "control")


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


@contextmanager
def _stage_cpu_ms(spent: dict[str, list[tuple[int, float]]]) -> Iterator[None]:
    """While open, every call of a :class:`Pipeline` stage appends (control cycle index, CPU ms) to ``spent[stage]``;
    the cycle index counts control calls, so a plan is charged to the cycle it ran in."""
    originals = {name: getattr(Pipeline, name) for name in STAGES}
    cycle = [0]

    def timed(name: str, stage: Callable[..., object]) -> Callable[..., object]:
        def call(self: Pipeline, *args: object, **kwargs: object) -> object:
            t0 = time.process_time()
            try:
                return stage(self, *args, **kwargs)
            finally:
                spent[name].append((cycle[0], (time.process_time() - t0) * 1e3))
                if name == "control":
                    cycle[0] += 1

        return call

    try:
        for name, stage in originals.items():
            setattr(Pipeline, name, timed(name, stage))
        yield
    finally:
        for name, stage in originals.items():
            setattr(Pipeline, name, stage)


def vision_cycle_figures(name: str, duration: float) -> list[dict]:
    """CPU time of every control cycle of a headless run of scene ``name`` with vision: mean, p95, the breakdown."""
    spent: dict[str, list[tuple[int, float]]] = {stage: [] for stage in STAGES}
    with _stage_cpu_ms(spent):
        run_headless(load_scene(name), duration=duration, seed=0, progress=False, observations="vision")
    cycles = len(spent["control"])
    per_stage = {stage: np.zeros(cycles) for stage in STAGES}
    for stage, calls in spent.items():
        for index, ms in calls:
            per_stage[stage][min(index, cycles - 1)] += ms
    total = per_stage["sense"] + per_stage["plan"] + per_stage["control"]
    common = {"cycles": cycles, "cpu": True, "simulated_s": duration}
    rows = [
        {"name": f"vision cycle mean {name}", "value": float(total.mean()), "unit": "ms", **common},
        {"name": f"vision cycle p95 {name}", "value": float(np.percentile(total, 95)), "unit": "ms", **common},
    ]
    for stage in STAGES:
        times = np.array([ms for _, ms in spent[stage]])
        rows.append({"name": f"vision cycle {stage} {name}", "value": float(times.mean()), "unit": "ms",
                     "p95_ms": float(np.percentile(times, 95)), "calls": int(times.shape[0]),
                     "share": round(float(per_stage[stage].sum() / total.sum()), 3)})
    return rows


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
    for name, duration in QUICK_VISION_RUNS if quick else VISION_RUNS:
        results += vision_cycle_figures(name, duration)
    return results
