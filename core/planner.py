"""The planning stage: from a target estimate, the robot's position and the map, to solved objectives (a Plan).

One ``step`` builds the boundary conditions of the objectives the ordering needs, solves each with the harmonic
solver (warm-started from the previous cycle's solution of the same objective) and returns a frozen ``Plan``. It holds
no thread and reads no clock; ``now`` is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core import harmonic
from core.compose import SolvedObjective
from core.geometry import kappa_field
from core.grid import GridSpec
from core.objectives import (
    Objective,
    disc_mask,
    line_band_mask,
    precision_objective,
    visibility_objective,
)
from core.scene import Ordering, PlannerSpec, Scene
from core.visibility import visible_from


@dataclass(frozen=True, slots=True)
class Plan:
    """The solved objectives of one planning cycle, and the fields behind them, for the controller and the console.

    ``dominant`` is phi_d, ``subordinate`` phi_s on its own constraints, ``subordinate_within`` phi_s|d (the last two
    are None for a single-objective ordering). Arrays are (ny, nx) on the scene's grid: ``kappa`` float64 with
    ``kappa_valid`` bool, ``visible`` bool (cells that see the target), ``cspace`` bool. ``target`` is the world
    position (m) planned for.
    """

    stamp: float
    target: tuple[float, float]
    ordering: Ordering
    dominant: SolvedObjective
    subordinate: SolvedObjective | None
    subordinate_within: SolvedObjective | None
    kappa: np.ndarray
    kappa_valid: np.ndarray
    visible: np.ndarray
    cspace: np.ndarray
    sweeps: dict[str, int] = field(default_factory=dict)
    converged: bool = True

    @property
    def objectives(self) -> tuple[SolvedObjective, ...]:
        return tuple(o for o in (self.dominant, self.subordinate, self.subordinate_within) if o is not None)


def _names(ordering: Ordering) -> tuple[str, str | None]:
    return {
        Ordering.PRECISION_SUBJECT_TO_VISIBILITY: ("visibility", "precision"),
        Ordering.VISIBILITY_SUBJECT_TO_PRECISION: ("precision", "visibility"),
        Ordering.VISIBILITY_ONLY: ("visibility", None),
        Ordering.PRECISION_ONLY: ("precision", None),
    }[ordering]


class Planner:
    """Builds and solves the objectives for the scene's camera and robot. Holds the warm-start solutions."""

    def __init__(self, scene: Scene, solver_options: dict | None = None):
        self.scene = scene
        self.grid: GridSpec = scene.grid
        self.solver_options = dict(solver_options or {})
        self._warm: dict[str, harmonic.HarmonicField] = {}
        self._cspace_key: bytes | None = None
        self._cspace: np.ndarray | None = None

    def cspace(self, occupied: np.ndarray) -> np.ndarray:
        """Configuration-space obstacles for ``occupied`` (bool (ny, nx)), cached until the map changes."""
        key = np.packbits(occupied).tobytes()
        if key != self._cspace_key:
            self._cspace = self.scene.cspace_mask(occupied)
            self._cspace_key = key
        assert self._cspace is not None
        return self._cspace

    def _solve(self, key: str, objective: Objective, sweeps: dict[str, int]) -> tuple[SolvedObjective, bool]:
        prev = self._warm.get(key)
        init = prev if prev is not None and prev.v.shape == objective.labels.shape else None
        sol = harmonic.solve(objective.labels, init=init, **self.solver_options)
        self._warm[key] = sol
        sweeps[key] = int(sol.sweeps)
        return SolvedObjective(objective.name, objective.labels, sol.v), bool(sol.converged)

    def step(
        self,
        target: tuple[float, float],
        robot_xy: tuple[float, float],
        occupied: np.ndarray,
        settings: PlannerSpec,
        now: float,
    ) -> Plan:
        """Plan for ``target`` (world m) with the robot at ``robot_xy`` (world m) on map ``occupied`` (bool (ny, nx))."""
        grid = self.grid
        scene = self.scene
        cspace = self.cspace(occupied)
        robot_cell = grid.world_to_cell(robot_xy)
        visible = visible_from(occupied, grid, target)
        # The person's keep-out disc shrinks to leave the robot's own cell outside it: when the person walks up to
        # the robot, the robot stays in free space and is pushed away instead of being trapped inside an obstacle.
        robot_center = grid.cell_center(*robot_cell)
        keep_radius = min(scene.subject.radius + scene.robot.radius, math.dist(robot_center, target))
        keepout = disc_mask(grid, target, keep_radius)
        kappa, kappa_valid = kappa_field(grid, scene.camera.position, target)
        band = line_band_mask(grid, scene.camera.position, target, settings.singular_band)
        clearance = disc_mask(grid, target, settings.clearance)

        def build(name: str, allowed: np.ndarray | None) -> Objective:
            if name == "visibility":
                return visibility_objective(
                    cspace, visible, keepout, settings.visibility_margin, grid.resolution, allowed, robot_cell
                )
            return precision_objective(
                kappa, kappa_valid, cspace, keepout, band, clearance, settings.precision_goals, allowed, robot_cell
            )

        dom_name, sub_name = _names(settings.ordering)
        sweeps: dict[str, int] = {}
        dominant_obj = build(dom_name, None)
        dominant, ok_d = self._solve(dom_name, dominant_obj, sweeps)
        subordinate = within = None
        ok_s = ok_w = True
        if sub_name is not None:
            subordinate, ok_s = self._solve(sub_name, build(sub_name, None), sweeps)
            within, ok_w = self._solve(f"{sub_name}|{dom_name}", build(sub_name, dominant_obj.goals), sweeps)
            within = SolvedObjective(f"{sub_name}|{dom_name}", within.labels, within.v)
        return Plan(
            stamp=now,
            target=(float(target[0]), float(target[1])),
            ordering=settings.ordering,
            dominant=dominant,
            subordinate=subordinate,
            subordinate_within=within,
            kappa=kappa,
            kappa_valid=kappa_valid,
            visible=visible,
            cspace=cspace,
            sweeps=sweeps,
            converged=ok_d and ok_s and ok_w,
        )
