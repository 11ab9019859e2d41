"""A run's snapshots as time series: what the report plots, one array per quantity, one entry per control cycle.

Everything comes from ``app.pipeline.Snapshot`` fields, so a recording and a run collected in memory give the same
series. Missing values are NaN (no estimate, no ground truth on hardware, no decision yet).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from app.pipeline import Snapshot
from core.angles import wrap_angle
from core.messages import TargetState
from core.planner import Plan

#: Target states in the order the report draws them (bottom to top).
STATES: tuple[TargetState, ...] = (TargetState.LOST, TargetState.SUSPECT, TargetState.PREDICTED, TargetState.OK)


@dataclass(frozen=True, slots=True)
class RunSeries:
    """Per control cycle (length n, time order): ``t`` stamp (s, the run's clock), ``robot`` pose (n, 3) x, y (m),
    yaw (rad); ``estimate`` (n, 2) the filter's mean (m, NaN when there is none) with ``estimate_ok`` (bool);
    ``truth`` (n, 2) the simulated person (m, NaN on hardware); ``kappa`` (m²/rad², this cycle's fix, NaN without
    one), ``lyapunov`` V of the running controller, ``speed`` the base's true speed in simulation or the commanded
    |v| on hardware and ``command`` the commanded |v| (m/s); ``state`` the index of the target state in ``STATES``
    (-1: no estimate yet); ``heading_error_stationary`` / ``_mobile`` the angle (rad, in [0, π]) between each
    camera's direction to the estimate and to the true person; ``triangulation_error`` |estimate − truth| (m) of OK
    estimates. ``occupied`` is the last map (bool (ny, nx)) and ``plan`` the last plan (None if none was made).
    """

    t: np.ndarray
    robot: np.ndarray
    estimate: np.ndarray
    estimate_ok: np.ndarray
    truth: np.ndarray
    kappa: np.ndarray
    lyapunov: np.ndarray
    speed: np.ndarray
    command: np.ndarray
    state: np.ndarray
    heading_error_stationary: np.ndarray
    heading_error_mobile: np.ndarray
    triangulation_error: np.ndarray
    occupied: np.ndarray | None
    plan: Plan | None

    @property
    def has_truth(self) -> bool:
        """Whether the run has ground truth (a simulated run)."""
        return bool(np.isfinite(self.truth).any())

    def __len__(self) -> int:
        return int(self.t.size)


def _angle_between(frm: tuple[float, float], a: np.ndarray, b: np.ndarray) -> float:
    """The unsigned angle (rad) at ``frm`` between the directions to ``a`` and to ``b`` (NaN if either is NaN)."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return math.nan
    da = math.atan2(float(a[1]) - frm[1], float(a[0]) - frm[0])
    db = math.atan2(float(b[1]) - frm[1], float(b[0]) - frm[0])
    return abs(float(wrap_angle(da - db)))


def series_from_snapshots(snapshots: Iterable[Snapshot], camera: tuple[float, float]) -> RunSeries:
    """The series of ``snapshots`` (time order); ``camera`` is the stationary camera's position (world m)."""
    rows: list[tuple[float, ...]] = []
    occupied: np.ndarray | None = None
    plan: Plan | None = None
    nan = math.nan
    for snap in snapshots:
        pose = snap.pose
        robot = (pose.x, pose.y, pose.yaw) if pose is not None else (nan, nan, nan)
        est = snap.estimate
        position = est.position if est is not None and est.position is not None else (nan, nan)
        ok = est is not None and est.ok and est.position is not None
        truth = snap.truth_subject if snap.truth_subject is not None else (nan, nan)
        kappa = est.kappa if est is not None and est.kappa is not None else nan
        lyapunov = snap.decision.lyapunov if snap.decision is not None else nan
        command = abs(snap.command.v)
        speed = snap.true_speed if snap.true_speed is not None else command
        state = STATES.index(est.state) if est is not None else -1
        e, tr = np.asarray(position, float), np.asarray(truth, float)
        stationary = _angle_between(camera, e, tr)
        mobile = _angle_between((robot[0], robot[1]), e, tr) if pose is not None else nan
        tri = math.dist(position, truth) if ok and np.isfinite(tr).all() else nan
        rows.append((snap.stamp, *robot, *position, float(ok), *truth, kappa, lyapunov, speed, command, state,
                     stationary, mobile, tri))
        occupied = snap.occupied
        plan = snap.plan if snap.plan is not None else plan
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 17)
    return RunSeries(
        t=a[:, 0], robot=a[:, 1:4], estimate=a[:, 4:6], estimate_ok=a[:, 6] > 0.5, truth=a[:, 7:9], kappa=a[:, 9],
        lyapunov=a[:, 10], speed=a[:, 11], command=a[:, 12], state=a[:, 13].astype(np.int64),
        heading_error_stationary=a[:, 14], heading_error_mobile=a[:, 15], triangulation_error=a[:, 16],
        occupied=occupied, plan=plan,
    )
