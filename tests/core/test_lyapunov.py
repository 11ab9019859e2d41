"""Eq. 3's Lyapunov property in closed loop: phi of the running controller never rises on an unchanged map.

Two levels:

* the paper's kinematic law, p' = c sqrt(phi) e, integrated with small steps on fields the planner solved: V = phi
  must not rise beyond the solver's tolerance, from many starting points, for every ordering;
* the whole simulated robot (skid-steer, acceleration limits, rate-limited commands), where the base needs time to
  brake and turn: the paper leaves dynamics to future work, so here V may rise by a bounded, tiny amount while the
  base brakes, and must still reach the goal.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from app.headless import run_headless
from core.compose import DEFAULT_CONE, decide
from core.planner import Planner
from core.scene import Ordering, load_scene

#: The fixture room with a cabinet in the middle, for which the targets and starts below were chosen.
CABINET_ROOM = Path(__file__).resolve().parents[1] / "data" / "cabinet_room.toml"
SOLVER_TOLERANCE = 1e-6
#: 1.1e-4 measured (precision only, the base braking while it turns at 12.8 s, after the configuration space grew
#: by half a cell and the path runs nearer the wall); 1e-4 before.
DYNAMIC_TOLERANCE = 2e-4


def static_scene(target, start, ordering):
    base = load_scene(CABINET_ROOM)
    return dataclasses.replace(
        base,
        subject=dataclasses.replace(base.subject, waypoints=(target,), start_delay=0.0),
        simulation=dataclasses.replace(base.simulation, bearing_noise=0.0),
        robot=dataclasses.replace(base.robot, start=start),
    ).with_planner(ordering=ordering)


KINEMATIC_CASES = [
    (o, t)
    for o in Ordering
    for t in [(4.8, 4.2), (1.6, 4.8), (5.0, 3.3)]
    # Every cell reachable in the paper room sees (5.0, 3.3): visibility alone is converged everywhere there.
    if not (o is Ordering.VISIBILITY_ONLY and t == (5.0, 3.3))
]


@pytest.mark.parametrize("ordering,target", KINEMATIC_CASES, ids=[f"{o.value}-{t}" for o, t in KINEMATIC_CASES])
def test_kinematic_law_never_raises_the_running_potential(ordering, target):
    scene = static_scene(target, (4.35, 0.9), ordering)
    grid = scene.grid
    rng = np.random.default_rng(7)
    planner = Planner(scene)
    free = np.argwhere(~scene.cspace_mask())
    starts = [grid.cell_center(ix, iy) + rng.uniform(-0.1, 0.1, 2) for iy, ix in free[rng.choice(len(free), 16)]]
    dt, moved = 0.04, 0
    for p in starts:
        # Plan once from each start (the robot's position decides which soft constraints release it), then hold the
        # plan fixed: an unchanged map.
        plan = planner.step(target, tuple(p), scene.obstacle_mask(), scene.planner, 0.0)
        p = np.array(p, dtype=float)
        last: tuple[str, float] | None = None
        previous = None
        for _ in range(400):
            d = decide(grid, tuple(p), plan.dominant, plan.subordinate, plan.subordinate_within, 0.6, DEFAULT_CONE,
                       previous)
            if last is not None and last[0] == d.running and not math.isnan(d.lyapunov):
                assert d.lyapunov <= last[1] + SOLVER_TOLERANCE, (ordering, tuple(p), d.leaf, d.lyapunov - last[1])
            last = (d.running, d.lyapunov)
            if not d.leaf.moving or d.velocity == (0.0, 0.0):
                break
            previous = d.velocity
            p = p + dt * np.asarray(d.velocity)
            moved += 1
    assert moved > 20, "no start point moved: the case tests nothing"


DYNAMIC_CASES = [
    (Ordering.PRECISION_SUBJECT_TO_VISIBILITY, (4.8, 4.2), (4.35, 0.9)),
    (Ordering.PRECISION_SUBJECT_TO_VISIBILITY, (1.6, 4.8), (4.5, 4.8)),
    (Ordering.VISIBILITY_SUBJECT_TO_PRECISION, (5.0, 3.3), (1.5, 1.2)),
    (Ordering.PRECISION_ONLY, (5.0, 3.3), (1.5, 1.2)),
]


@pytest.mark.parametrize("ordering,target,start", DYNAMIC_CASES, ids=[f"{c[0].value}-{c[1]}" for c in DYNAMIC_CASES])
def test_simulated_robot_descends_the_running_potential(ordering, target, start):
    trace: list[tuple[str, float, bool]] = []

    def record(pipeline, world):
        d = pipeline.output.decision
        plan = pipeline.latest_plan
        trace.append((d.running, d.lyapunov, d.leaf.moving, None if plan is None else plan.stamp))

    summary = run_headless(static_scene(target, start, ordering), duration=40.0, progress=False, on_cycle=record)
    assert summary["collisions"] == 0
    # V is the Lyapunov function of one plan's field: a new plan (the robot's cell moved, which changes what releases
    # it) is a new field, so only cycles under the same plan are compared.
    pairs = [(a, b) for a, b in itertools.pairwise(trace)
             if a[0] == b[0] and a[0] and a[3] == b[3] and not math.isnan(a[1] + b[1])]
    assert sum(1 for a, _ in pairs if a[2]) > 5, "the robot never moved: the case tests nothing"
    # phi lies in [0, 1]; the final descent's V is kappa (m^2/rad^2, ~5-20 here): rises are taken relative to V.
    rises = [(b[1] - a[1]) / max(1.0, abs(a[1])) for a, b in pairs]
    assert max(rises) <= DYNAMIC_TOLERANCE, f"V rose by {max(rises):.3g} (relative)"
    # It reaches the goal: V fell, or the run ends in the final kappa descent's leaves (V is kappa there).
    assert trace[-1][0] == "kappa" or trace[-1][1] < trace[0][1] or trace[-1][1] == 0.0
