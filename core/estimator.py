"""Target estimation: a tracking filter over the person's position and velocity, fed by triangulated fixes.

Each cycle the stationary and mobile world bearings are triangulated (``core.geometry.triangulate``). A fix ``z``
(world m) has the measurement covariance ``R = J Σθ Jᵀ`` (m²), where ``J`` is the viewpoint Jacobian at the fix
(Eq. 4) and ``Σθ = σθ² I`` the heading noise of each camera (rad²): near the singular line ``J`` blows up, so a fix
there is weak and moves the estimate little. This goes beyond the paper, which uses κ only to plan. With more
cameras, :meth:`TrackingEstimator.step_all` takes every bearing of the cycle: the fix and its covariance are
``core.fusion.fuse``'s (the weighted least-squares point of all bearings, ``R = I⁻¹``), gated and filtered the same.

The filter is a constant-velocity Kalman filter on ``x = (px, py, vx, vy)`` with white-acceleration process noise.
A fix is gated twice before it may update the track:

* by the map: a fix outside the room, inside an obstacle or hidden by the map from a camera that reports it is never
  accepted (nobody stands in a wall, and no camera sees through one);
* by its Mahalanobis distance ``d² = yᵀ S⁻¹ y`` to the prediction, ``S = H P Hᵀ + R``, against ``gate`` (a χ² bound
  with two degrees of freedom).

A new track starts tentative (SUSPECT) and is confirmed after ``confirm`` consecutive gated fixes, so a single false
match cannot start an OK track. After ``drop_after`` rejections in a row, or ``horizon`` seconds without an accepted
fix, the track is LOST and the next map-valid fix starts a new tentative one. The states are those of
:class:`core.messages.TargetState`.

Delay: a fix is applied at its bearings' mean stamp (frames from other hosts arrive late, stamped when taken) and
the estimate predicted on to the cycle's time (``_fix_time``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.fusion import fuse, kappa_n
from core.geometry import NoFix, kappa, triangulate, viewpoint_jacobian
from core.grid import GridSpec
from core.messages import Bearing, TargetEstimate, TargetState
from core.visibility import line_of_sight

#: Measurement matrix: a fix observes the position only.
_H = np.hstack([np.eye(2), np.zeros((2, 2))])


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    """The filter's parameters.

    ``heading_sigma`` (rad): each camera's heading noise σθ. ``accel_sigma`` (m/s²): the person's acceleration noise.
    ``gate``: the Mahalanobis bound on d² (13.8 is χ²₂ at 99.9 %). ``ok_sigma`` (m): an updated track whose
    position standard deviation (largest axis) exceeds this is PREDICTED, not OK. ``confirm``: gated fixes in a row
    that confirm a new track. ``drop_after``: rejected fixes in a row that drop the track. ``horizon`` (s): the
    longest coast without an accepted fix before the track is LOST. ``max_speed`` (m/s): the initial velocity's
    standard deviation. ``person_radius`` (m): how much of the person may be hidden before a fix counts as unseen.
    """

    heading_sigma: float = math.radians(1.0)
    accel_sigma: float = 1.0
    gate: float = 13.8
    ok_sigma: float = 0.25
    confirm: int = 3
    drop_after: int = 10
    horizon: float = 3.0
    max_speed: float = 1.5
    person_radius: float = 0.25


def fix_covariance(
    c1: tuple[float, float], c2: tuple[float, float], fix: np.ndarray,
    heading_sigma: float | tuple[float, float],
) -> np.ndarray:
    """The fix's covariance ``J Σθ Jᵀ`` (m², (2, 2)) for observers ``c1``, ``c2`` and fix (world m, (2,)).

    ``heading_sigma`` is the bearings' standard deviation (rad): one for both, or ``(σ1, σ2)``, so that
    ``Σθ = diag(σ1², σ2²)``. Raises ``NoFix`` on the singular line.
    """
    j = viewpoint_jacobian(c1, c2, fix)
    s1, s2 = heading_sigma if isinstance(heading_sigma, tuple) else (heading_sigma, heading_sigma)
    # Equal σ keeps the scalar form, so a scene of equal cameras tracks exactly as before per-camera σ existed.
    covariance: np.ndarray = s1**2 * (j @ j.T) if s1 == s2 else (j * np.square((s1, s2))) @ j.T
    return covariance


def map_problem(
    grid: GridSpec, occupied: np.ndarray, xy: np.ndarray, observers: tuple[Bearing, ...], radius: float
) -> str | None:
    """Why no person seen by ``observers`` can stand at ``xy`` (world m) on map ``occupied`` (bool (ny, nx)), or
    None if one can.

    A person cannot stand outside the room or inside an obstacle, nor where the map hides them from a camera that
    reports them. "Hidden" is judged for the person's near side, ``radius`` (m) back towards the camera, so a person
    beside an obstacle's corner is not hidden by the corner's cell.
    """
    where = f"fix ({xy[0]:.2f}, {xy[1]:.2f}) m"
    if not grid.contains_point(xy):
        return f"{where} is outside the room"
    ix, iy = grid.world_to_cell(xy)
    if occupied[iy, ix]:
        return f"{where} is inside an obstacle"
    for b in observers:
        gap = math.dist(b.origin, xy)
        near = xy + (np.asarray(b.origin) - xy) * min(radius / gap, 1.0) if gap > 0.0 else xy
        if not line_of_sight(occupied, grid, b.origin, (float(near[0]), float(near[1]))):
            return f"{where} is hidden from the {b.camera} camera"
    return None


class TrackingEstimator:
    """The estimation stage: triangulate, gate, filter. Holds the track; everything else comes in through ``step``."""

    def __init__(self, grid: GridSpec, config: TrackerConfig = TrackerConfig()):
        self.grid = grid
        self.config = config
        self._x: np.ndarray | None = None  # (4,) state mean: m, m, m/s, m/s
        self._P: np.ndarray | None = None  # (4, 4) state covariance
        self._stamp = 0.0  # time (s) of the state
        self._last_fix: float | None = None  # time (s) of the last accepted fix
        self._confirmed = 0  # accepted fixes on this track (confirm or more: confirmed)
        self._rejected = 0  # rejected fixes in a row
        self.last: TargetEstimate | None = None

    def step(
        self, stationary: Bearing | None, mobile: Bearing | None, now: float, occupied: np.ndarray,
        sigmas: tuple[float, float] | None = None,
    ) -> TargetEstimate:
        """Estimate the target at ``now`` (s) from this cycle's bearings (None where a camera has none) on the map
        ``occupied`` (bool (ny, nx), the scene's grid). ``sigmas`` (rad) are the two cameras' heading noise
        (default: ``config.heading_sigma`` for both)."""
        self._predict(self._fix_time((stationary, mobile), now))
        if self._x is not None and self._last_fix is not None and now - self._last_fix > self.config.horizon:
            self._drop()
        if stationary is None or mobile is None:
            missing = " and ".join(n for n, b in (("stationary", stationary), ("mobile", mobile)) if b is None)
            return self._coast(now, f"no bearing from the {missing} camera")
        try:
            z = triangulate(stationary.origin, stationary.bearing, mobile.origin, mobile.bearing)
            R = fix_covariance(stationary.origin, mobile.origin, z,
                               self.config.heading_sigma if sigmas is None else sigmas)
            k = kappa(stationary.origin, mobile.origin, z)
        except NoFix as exc:
            return self._coast(now, str(exc))
        return self._update(now, z, R, k, (stationary, mobile), occupied)

    def step_all(
        self, bearings: Sequence[Bearing], now: float, occupied: np.ndarray, sigmas: Sequence[float] | None = None
    ) -> TargetEstimate:
        """Estimate the target at ``now`` (s) from every bearing of this cycle (any number of cameras, with the
        heading noise ``sigmas``, rad, one per bearing; default ``config.heading_sigma`` for every one) on the map
        ``occupied`` (bool (ny, nx)).

        The fix is ``core.fusion.fuse``'s weighted least-squares point and its covariance ``I⁻¹``; the estimate's
        ``kappa`` is the fix's κₙ with σ = 1 rad (m²/rad², the paper's κ for two cameras). Gating, confirmation and
        loss are those of :meth:`step`, which this equals for one stationary and one mobile bearing up to rounding.
        A non-finite bearing or origin gives no fix (the track coasts and the reason names the camera).
        """
        self._predict(self._fix_time(bearings, now))
        if self._x is not None and self._last_fix is not None and now - self._last_fix > self.config.horizon:
            self._drop()
        if len(bearings) < 2:
            seen = ", ".join(b.camera for b in bearings) or "none"
            return self._coast(now, f"bearings from {len(bearings)} camera(s) ({seen}): a fix needs two")
        try:
            fix = fuse(bearings, self.config.heading_sigma if sigmas is None else sigmas)
            k = kappa_n([b.origin for b in bearings], fix.z)  # σ = 1: the paper's units, whatever the cameras' σ
        except ValueError as exc:  # NoFix, or a non-finite bearing from a broken source: coast and say which
            return self._coast(now, str(exc))
        return self._update(now, fix.z, fix.R, k, tuple(bearings), occupied)

    def _fix_time(self, bearings: Sequence[Bearing | None], now: float) -> float:
        """When this cycle's fix was seen (s): the mean stamp of its bearings (frames from other hosts arrive late,
        stamped when they were taken), kept between the state's time and ``now``. The filter is updated at that
        time and the estimate is then predicted to ``now``, which compensates a delay shorter than a cycle; an
        older fix is taken at the state's time (bearings past the source's horizon never get here). Sources in
        this process stamp bearings ``now``, for which nothing changes."""
        stamps = [b.stamp for b in bearings if b is not None]
        t = sum(stamps) / len(stamps) if stamps else now
        return min(max(t, self._stamp), now) if math.isfinite(t) else now

    def _update(
        self, now: float, z: np.ndarray, R: np.ndarray, k: float, observers: tuple[Bearing, ...], occupied: np.ndarray
    ) -> TargetEstimate:
        """Gate the fix ``z`` (world m, (2,)) with covariance ``R`` (m², (2, 2)) and conditioning ``k`` (m²/rad²)
        from ``observers`` by the map and the prediction, then accept or reject it."""
        score = min(b.score for b in observers)
        problem = map_problem(self.grid, occupied, z, observers, self.config.person_radius)
        if problem is None and self._x is not None:
            problem = self._gate_problem(z, R)
        if problem is not None:
            return self._reject(now, f"rejected: {problem}", k, score)
        return self._accept(now, z, R, k, score)

    # ---- filter

    def _predict(self, now: float) -> None:
        """Propagate the state to ``now`` (s) under the constant-velocity model; the covariance grows."""
        if self._x is None or self._P is None:
            self._stamp = now
            return
        dt = max(now - self._stamp, 0.0)
        self._stamp = now
        if dt == 0.0:
            return
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.config.accel_sigma**2
        # Discrete white-acceleration noise, per axis [[dt^3/3, dt^2/2], [dt^2/2, dt]] * q.
        Q = np.zeros((4, 4))
        for i in (0, 1):
            Q[i, i] = q * dt**3 / 3.0
            Q[i, i + 2] = Q[i + 2, i] = q * dt**2 / 2.0
            Q[i + 2, i + 2] = q * dt
        self._x = F @ self._x
        self._P = F @ self._P @ F.T + Q

    def _gate_problem(self, z: np.ndarray, R: np.ndarray) -> str | None:
        """None when fix ``z`` (m, (2,)) with covariance ``R`` (m², (2, 2)) is within the gate of the prediction."""
        assert self._x is not None and self._P is not None
        y = z - _H @ self._x
        S = _H @ self._P @ _H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 > self.config.gate:
            return f"fix jumped {float(np.hypot(*y)):.2f} m (Mahalanobis {math.sqrt(d2):.1f} sigma)"
        return None

    def _accept(self, now: float, z: np.ndarray, R: np.ndarray, k: float, score: float) -> TargetEstimate:
        if self._x is None or self._P is None:
            self._start(z, R)
            reason = "new track"
        else:
            S = _H @ self._P @ _H.T + R
            K = self._P @ _H.T @ np.linalg.inv(S)
            self._x = self._x + K @ (z - _H @ self._x)
            # Joseph form: stays symmetric positive definite however weak or strong the fix.
            IKH = np.eye(4) - K @ _H
            self._P = IKH @ self._P @ IKH.T + K @ R @ K.T
            reason = "fix accepted"
        self._last_fix = self._stamp  # the fix's own time (see _fix_time)
        self._confirmed += 1
        self._rejected = 0
        if self._confirmed < self.config.confirm:
            return self._emit(now, TargetState.SUSPECT, f"{reason}: {self._confirmed}/{self.config.confirm} to confirm",
                              k, score)
        sigma = self._position_sigma()
        if sigma > self.config.ok_sigma:
            return self._emit(now, TargetState.PREDICTED, f"weak fix: position sigma {sigma:.2f} m", k, score)
        return self._emit(now, TargetState.OK, "", k, score)

    def _reject(self, now: float, reason: str, k: float, score: float) -> TargetEstimate:
        self._rejected += 1
        if self._x is not None and self._confirmed < self.config.confirm:
            # A tentative track that the next fix contradicts was probably a false match: start over.
            self._drop()
            reason += " (tentative track dropped)"
        elif self._rejected >= self.config.drop_after:
            self._drop()
            reason += f" ({self.config.drop_after} in a row: track dropped)"
        state = TargetState.LOST if self._x is None else TargetState.SUSPECT
        return self._emit(now, state, reason, k, score)

    def _coast(self, now: float, reason: str) -> TargetEstimate:
        """No fix this cycle: the track coasts on its prediction (PREDICTED) until the horizon, then it is LOST."""
        if self._x is None:
            return self._emit(now, TargetState.LOST, reason)
        if self._confirmed < self.config.confirm:
            return self._emit(now, TargetState.SUSPECT, f"{reason} (track not confirmed)")
        return self._emit(now, TargetState.PREDICTED, reason)

    def _start(self, z: np.ndarray, R: np.ndarray) -> None:
        self._x = np.array([z[0], z[1], 0.0, 0.0])
        self._P = np.zeros((4, 4))
        self._P[:2, :2] = R
        self._P[2:, 2:] = np.eye(2) * self.config.max_speed**2
        self._confirmed = 0

    def _drop(self) -> None:
        """Forget the track (the last estimate still shows where it was)."""
        self._x = self._P = None
        self._confirmed = 0
        self._rejected = 0

    def _position_sigma(self) -> float:
        """The largest standard deviation (m) of the position covariance."""
        assert self._P is not None
        return math.sqrt(float(np.linalg.eigvalsh(self._P[:2, :2])[-1]))

    def _emit(
        self, now: float, state: TargetState, reason: str, k: float | None = None, score: float | None = None
    ) -> TargetEstimate:
        self._predict(now)  # a fix taken before ``now`` (see _fix_time): the estimate is of ``now``
        if self._x is None or self._P is None:
            held = self.last.position if self.last is not None else None
            estimate = TargetEstimate(held, now, state, k, score, reason, last_fix_stamp=self._last_fix)
        else:
            P = self._P[:2, :2]
            estimate = TargetEstimate(
                position=(float(self._x[0]), float(self._x[1])),
                stamp=now,
                state=state,
                kappa=k,
                score=score,
                reason=reason,
                velocity=(float(self._x[2]), float(self._x[3])),
                covariance=((float(P[0, 0]), float(P[0, 1])), (float(P[1, 0]), float(P[1, 1]))),
                last_fix_stamp=self._last_fix,
            )
        self.last = estimate
        return estimate
