"""Benchmark of one planning and one control cycle on each shipped scene (ideal bearings, simulated clock)."""

from __future__ import annotations

import time

import numpy as np

from app.warmup import warmup
from core.controller import Controller
from core.messages import Pose2D
from core.planner import Planner
from core.scene import load_scene
from drivers.sim.subject import SubjectWalk

SCENES = ("paper_room", "l_room", "two_rooms", "office")


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False) -> list[dict]:
    warmup()
    results = []
    for name in SCENES[:2] if quick else SCENES:
        scene = load_scene(name)
        occupied = scene.obstacle_mask()
        target = SubjectWalk(scene.subject).position(1e9)
        planner = Planner(scene)
        start = scene.robot.start
        cold = _best(lambda: Planner(scene).step(target, start, occupied, scene.planner, 0.0), 1 if quick else 3)
        planner.step(target, start, occupied, scene.planner, 0.0)
        # A warm re-plan after the target moved by one cell, as at plan rate while the subject walks.
        moved = (target[0] + scene.grid.resolution, target[1])
        warm = _best(lambda: planner.step(moved, start, occupied, scene.planner, 0.0), 3)
        plan = planner.step(moved, start, occupied, scene.planner, 0.0)
        controller = Controller(scene)
        pose = Pose2D(start[0], start[1], scene.robot.yaw)
        control = _best(lambda: controller.step(plan, pose, scene.planner.c, 0.0, 0.1), 20)
        cells = int(np.prod(scene.grid.shape))
        results += [
            {"name": f"plan cold {name}", "value": cold * 1e3, "unit": "ms", "cells": cells},
            {"name": f"plan warm {name}", "value": warm * 1e3, "unit": "ms", "cells": cells,
             "speedup_vs_cold": round(cold / warm, 2)},
            {"name": f"control cycle {name}", "value": control * 1e3, "unit": "ms", "cells": cells},
        ]
    return results
