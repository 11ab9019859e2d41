"""Run metrics: what a headless run reports (collisions, clearance, visibility, kappa, leaves, cycle times)."""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from core.angles import wrap_angle
from core.fusion import kappa_n
from core.geometry import NoFix, kappa
from core.messages import Pose2D, TargetEstimate, TargetState
from core.objectives import component_of
from core.planner import allowed_cells, task_masks
from core.scene import PlannerSpec, Scene
from core.team import contact_distance
from core.visibility import line_of_sight, visible_from


def kappa_percentile(
    scene: Scene,
    settings: PlannerSpec,
    occupied: np.ndarray,
    robot_xy: tuple[float, float],
    target: tuple[float, float],
) -> tuple[float, int]:
    """Rank of the robot cell's kappa among the planner's allowed cells reachable from it, as a fraction.

    The allowed cells are ``core.planner.allowed_cells`` for ``target`` (world m) on map ``occupied`` (bool
    (ny, nx)) with ``settings``: free in configuration space, outside the keep-out and clearance discs, off the
    singular band, seeing the target, with a fix. Of these, the ones 4-connected to the robot's cell through free
    configuration space count (all of them if the robot's cell is blocked). 0 is the best cell; a robot whose own cell
    is not among them gets 1, the worst. Returns the fraction and the number of counted cells.
    """
    grid = scene.grid
    cspace = scene.cspace_mask(occupied)
    cell = grid.world_to_cell(robot_xy)
    reach = component_of(~cspace, cell)
    if not reach.any():
        reach = ~cspace
    masks = task_masks(scene, settings, target, cell)
    allowed = reach & allowed_cells(cspace, visible_from(occupied, grid, target), masks)
    n = int(allowed.sum())
    if n == 0 or not grid.contains_cell(*cell) or not allowed[cell[1], cell[0]]:
        return 1.0, n
    k = masks.kappa
    return float(np.count_nonzero(k[allowed] < k[cell[1], cell[0]])) / n, n


#: Wrong fixes: an OK estimate farther than this (m) from the true position.
WRONG_FIX_M = 0.5


@dataclass
class RunMetrics:
    """Accumulates per-cycle figures of a run; ``summary`` turns them into the JSON that ``headless`` prints.

    Visibility, kappa and blindness are measured from ``warmup_s`` after tracking started (the robot needs that long
    to reach its first vantage point), wrong fixes over the tracking cycles.
    """

    scene: Scene
    warmup_s: float = 10.0
    cycles: int = 0
    collisions: int = 0
    min_clearance: float = math.inf
    visible_cycles: int = 0
    counted_cycles: int = 0
    kappas: list[float] = field(default_factory=list)
    leaves: Counter = field(default_factory=Counter)
    cycle_ms: list[float] = field(default_factory=list)
    plan_ms: list[float] = field(default_factory=list)
    estimate_errors: list[float] = field(default_factory=list)
    heading_errors: dict[str, list[float]] = field(default_factory=lambda: {"stationary": [], "mobile": []})
    sensing_cycles: int = 0
    lost_cycles: int = 0
    acquisitions: int | None = None
    distance: float = 0.0
    tracking_started: float | None = None
    tracking_cycles: int = 0
    wrong_fixes: int = 0
    states: Counter = field(default_factory=Counter)
    longest_blind: float = 0.0
    _blind_since: float | None = None
    _in_contact: bool = False
    _last_xy: tuple[float, float] | None = None

    def physics(self, clearance: float, bumped: bool) -> None:
        """Record one physics step's clearance (m) and contact; a collision is a new contact."""
        self.min_clearance = min(self.min_clearance, clearance)
        if bumped and not self._in_contact:
            self.collisions += 1
        self._in_contact = bumped

    def control(
        self,
        t: float,
        occupied: np.ndarray,
        robot_xy: tuple[float, float],
        subject_xy: tuple[float, float],
        estimate: TargetEstimate | None,
        tracking: bool,
        leaf: str,
        cycle_ms: float,
    ) -> None:
        """Record one control cycle at time ``t`` (s) against ground truth: positions world m, ``estimate`` the
        pipeline's, ``tracking`` whether the robot was tracking."""
        self.cycles += 1
        self.leaves[leaf] += 1
        self.cycle_ms.append(cycle_ms)
        if self._last_xy is not None:
            self.distance += math.dist(self._last_xy, robot_xy)
        self._last_xy = robot_xy
        state = estimate.state if estimate is not None else TargetState.LOST
        self.states[state.value] += 1
        ok_xy = estimate.position if estimate is not None and estimate.ok else None
        if ok_xy is not None:
            self.estimate_errors.append(math.dist(ok_xy, subject_xy))
        if tracking:
            if self.tracking_started is None:
                self.tracking_started = t
            self.tracking_cycles += 1
            self.wrong_fixes += int(ok_xy is not None and math.dist(ok_xy, subject_xy) > WRONG_FIX_M)
        if self.tracking_started is None or t < self.tracking_started + self.warmup_s:
            return
        self.counted_cycles += 1
        visible = line_of_sight(occupied, self.scene.grid, robot_xy, subject_xy)
        self.visible_cycles += int(visible)
        self._blind(t, visible)
        try:
            self.kappas.append(kappa(self.scene.camera.position, robot_xy, subject_xy))
        except NoFix:
            pass

    def _blind(self, t: float, visible: bool) -> None:
        """Follow the spans in which the robot has no line of sight to the person: a span lasts (s) from its first
        blind cycle to its last."""
        if visible:
            self._blind_since = None
            return
        if self._blind_since is None:
            self._blind_since = t
        self.longest_blind = max(self.longest_blind, t - self._blind_since)

    def bearings(self, measured: dict[str, float | None], truth: dict[str, float]) -> None:
        """Record one sensing cycle's world bearings (rad) per camera against the true ones (rad); None = no bearing."""
        for name, value in measured.items():
            if value is not None:
                error = wrap_angle(value - truth[name])
                self.heading_errors[name].append(abs(math.degrees(error)))

    def tracking(self, lost: bool, acquisitions: int) -> None:
        """Record one sensing cycle's tracking state (LOST or not) and the acquisitions counted so far."""
        self.sensing_cycles += 1
        self.lost_cycles += int(lost)
        self.acquisitions = acquisitions

    def _bearing_fraction(self, name: str) -> float | None:
        """The fraction of control cycles in which camera ``name`` produced a bearing."""
        return round(len(self.heading_errors[name]) / self.cycles, 4) if self.cycles else None

    def _heading_summary(self) -> dict:
        """Heading error percentiles (deg) per camera and the worse of the two; None without bearings."""
        out: dict[str, float | None] = {}
        for q in (50, 95):
            per_camera = {
                name: float(np.percentile(errors, q)) if errors else None
                for name, errors in self.heading_errors.items()
            }
            known = [v for v in per_camera.values() if v is not None]
            out[f"heading_error_deg_p{q}"] = round(max(known), 4) if known else None
            for name, value in per_camera.items():
                out[f"heading_error_deg_p{q}_{name}"] = None if value is None else round(value, 4)
        return out

    def summary(
        self,
        duration: float,
        occupied: np.ndarray,
        robot_xy: tuple[float, float],
        subject_xy: tuple[float, float],
        settings: PlannerSpec,
    ) -> dict:
        """The run's figures as JSON-ready values; the final position's kappa rank is taken with ``settings`` (the
        planner's at the end of the run) on map ``occupied``, positions world m."""
        pct, n_allowed = kappa_percentile(self.scene, settings, occupied, robot_xy, subject_xy)
        measured = self.counted_cycles > 0  # the run went on past tracking start + warmup
        cyc = np.asarray(self.cycle_ms) if self.cycle_ms else np.zeros(1)
        err = np.asarray(self.estimate_errors) if self.estimate_errors else np.zeros(0)
        return {
            "scene": self.scene.name,
            "duration_s": duration,
            "cycles": self.cycles,
            "collisions": self.collisions,
            "min_clearance_m": round(float(self.min_clearance), 4),
            "visible_fraction": round(self.visible_cycles / self.counted_cycles, 4) if self.counted_cycles else None,
            "mean_kappa": round(float(np.mean(self.kappas)), 4) if self.kappas else None,
            "final_kappa_percentile": round(pct, 4) if measured else None,
            "final_allowed_cells": n_allowed,
            "tracking_started_s": None if self.tracking_started is None else round(self.tracking_started, 3),
            "wrong_fix_fraction": round(self.wrong_fixes / self.tracking_cycles, 4) if self.tracking_cycles else None,
            "longest_blind_s": round(self.longest_blind, 3) if measured else None,
            "target_states": {s.value: self.states[s.value] for s in TargetState},
            "leaves": dict(sorted(self.leaves.items())),
            "mean_cycle_ms": round(float(cyc.mean()), 3),
            "p95_cycle_ms": round(float(np.percentile(cyc, 95)), 3),
            "mean_plan_ms": round(float(np.mean(self.plan_ms)), 3) if self.plan_ms else None,
            "distance_m": round(self.distance, 3),
            "triangulation_rmse_m": round(float(np.sqrt(np.mean(err**2))), 4) if err.size else None,
            **self._heading_summary(),
            "bearing_fraction_stationary": self._bearing_fraction("stationary"),
            "bearing_fraction_mobile": self._bearing_fraction("mobile"),
            "lost_fraction": round(self.lost_cycles / self.sensing_cycles, 4) if self.sensing_cycles else None,
            "acquisitions": self.acquisitions,
            "final_robot_m": [round(robot_xy[0], 3), round(robot_xy[1], 3)],
            "final_subject_m": [round(subject_xy[0], 3), round(subject_xy[1], 3)],
        }


def best_pair_kappa(observers: Sequence[tuple[float, float]], target: tuple[float, float]) -> float | None:
    """The lowest κ (m²/rad², σ = 1) of any two of ``observers`` (world m) for ``target``, or None if no pair has a
    fix."""
    best = None
    for pair in itertools.combinations(observers, 2):
        try:
            k = kappa_n(list(pair), target)
        except NoFix:
            continue
        best = k if best is None else min(best, k)
    return best


@dataclass
class TeamTally:
    """What a headless run of many observers counts besides ``RunMetrics`` (which follows the first robot and the
    first stationary camera): per control cycle once the person has first been fixed, each robot's line of sight
    and the team's κₙ (σ = 1, at the true person, every stationary camera and robot) against the best single
    pair's; per physics step, contacts between robots, judged on the footprints' circumscribed discs, which touch
    before the footprints do (so ``robot_contacts`` counts at least every real one)."""

    scene: Scene
    cycles: int = 0
    fixed: bool = False
    seen: list[int] = field(default_factory=list)
    kappa_team: list[float] = field(default_factory=list)
    kappa_pair: list[float] = field(default_factory=list)
    contacts: int = 0
    touching: frozenset[tuple[int, int]] = frozenset()
    min_gap: float = math.inf
    guard_stops: int = 0
    leaves: list[Counter] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.seen = [0] * len(self.scene.robots)
        self.leaves = [Counter() for _ in self.scene.robots]

    def control(self, poses: Sequence[Pose2D], subject: tuple[float, float], occupied: np.ndarray,
                estimate: TargetEstimate | None, leaves: Sequence[str], guarded: Sequence[str]) -> None:
        """One control cycle: the robots at ``poses``, the true person at ``subject`` (world m), the map
        ``occupied`` (bool (ny, nx)), the pipeline's ``estimate``, each robot's decision leaf and guard reason."""
        self.guard_stops += sum(1 for why in guarded if why)
        for counts, leaf in zip(self.leaves, leaves, strict=True):
            counts[leaf] += 1
        self.fixed = self.fixed or (estimate is not None and estimate.state is TargetState.OK)
        if not self.fixed:
            return
        self.cycles += 1
        for k, p in enumerate(poses):
            self.seen[k] += line_of_sight(occupied, self.scene.grid, (p.x, p.y), subject)
        positions = [(p.x, p.y) for p in poses]
        team = self.kappa_n(positions, subject)
        pair = best_pair_kappa([c.position for c in self.scene.cameras] + positions, subject)
        if team is not None and pair is not None:
            self.kappa_team.append(team)
            self.kappa_pair.append(pair)

    def kappa_n(self, positions: Sequence[tuple[float, float]], subject: tuple[float, float]) -> float | None:
        """κₙ (m²/rad², σ = 1) of every stationary camera and the robots at ``positions`` (world m), None: no fix."""
        try:
            return kappa_n([c.position for c in self.scene.cameras] + list(positions), subject)
        except NoFix:
            return None

    def physics(self, poses: Sequence[Pose2D]) -> None:
        """One physics step: count robot-robot contacts (a new pair of discs touching is one collision)."""
        touching = set()
        for (i, a), (j, b) in itertools.combinations(enumerate(poses), 2):
            gap = math.hypot(a.x - b.x, a.y - b.y) - contact_distance(self.scene.robots[i], self.scene.robots[j])
            self.min_gap = min(self.min_gap, gap)
            if gap <= 0.0:
                touching.add((i, j))
        self.contacts += len(touching - self.touching)
        self.touching = frozenset(touching)

    def summary(self, poses: Sequence[Pose2D], subject: tuple[float, float], wall_bumps: int,
                viewpoints: Sequence[tuple[float, float]] | None) -> dict:
        """The run's team figures (see the README) for the robots' final ``poses``, the person's final position,
        the walls' and the person's bumps of every robot and the last plan's ``viewpoints``."""
        robots = self.scene.robots
        final = [(p.x, p.y) for p in poses]
        cycles = max(self.cycles, 1)

        def rounded(x: float | None, digits: int = 4) -> float | None:
            return None if x is None or not math.isfinite(x) else round(x, digits)

        def by_robot(points: Sequence[tuple[float, float]]) -> dict[str, list[float]]:
            return {r.name: [round(x, 3), round(y, 3)] for r, (x, y) in zip(robots, points, strict=True)}

        return {
            "robots": [r.name for r in robots],
            "cameras": [c.name for c in self.scene.cameras],
            "collisions": self.contacts + wall_bumps,
            "robot_contacts": self.contacts,
            "wall_bumps": wall_bumps,
            "min_robot_gap_m": rounded(self.min_gap if len(robots) > 1 else None),
            "guard_stops": self.guard_stops,
            "visible_fraction": rounded(float(np.mean(self.seen)) / cycles),
            "visible_fraction_by_robot": {r.name: rounded(s / cycles) for r, s in zip(robots, self.seen,
                                                                                     strict=True)},
            "kappa_n_final": rounded(self.kappa_n(final, subject)),
            "best_pair_kappa_final": rounded(best_pair_kappa([c.position for c in self.scene.cameras] + final,
                                                             subject)),
            "kappa_n_mean": rounded(float(np.mean(self.kappa_team)) if self.kappa_team else None),
            "best_pair_kappa_mean": rounded(float(np.mean(self.kappa_pair)) if self.kappa_pair else None),
            "final_robots_m": by_robot(final),
            "final_viewpoints_m": None if viewpoints is None else by_robot(viewpoints),
            "final_subject_m": [round(subject[0], 3), round(subject[1], 3)],
            "tracked_cycles": self.cycles,
            "leaves": {r.name: dict(counts) for r, counts in zip(robots, self.leaves, strict=True)},
        }
