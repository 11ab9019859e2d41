"""Target estimation: two world bearings -> a triangulated position with its conditioning, with outlier gating."""

from __future__ import annotations

import math

from core.geometry import NoFix, kappa, triangulate
from core.messages import Bearing, TargetEstimate


class TriangulationEstimator:
    """Triangulates the stationary and mobile bearings and gates fixes that jump faster than a person can walk.

    ``max_speed`` (m/s) bounds the target's speed; a fix farther than ``max_speed * dt + slack`` (m) from the last
    accepted one is rejected as an outlier, unless ``max_rejections`` fixes in a row were rejected (then the new one
    is taken: the old track was probably wrong).
    """

    def __init__(self, max_speed: float = 2.0, slack: float = 0.5, max_rejections: int = 5):
        self.max_speed = max_speed
        self.slack = slack
        self.max_rejections = max_rejections
        self.last: TargetEstimate | None = None
        self._rejected = 0

    def _hold(self, now: float, reason: str) -> TargetEstimate:
        position = self.last.position if self.last is not None else None
        return TargetEstimate(position=position, stamp=now, ok=False, reason=reason)

    def step(self, stationary: Bearing | None, mobile: Bearing | None, now: float) -> TargetEstimate:
        """Estimate the target at time ``now`` (s) from this cycle's bearings (None where a camera has none)."""
        if stationary is None or mobile is None:
            missing = " and ".join(n for n, b in (("stationary", stationary), ("mobile", mobile)) if b is None)
            return self._hold(now, f"no bearing from the {missing} camera")
        try:
            p = triangulate(stationary.origin, stationary.bearing, mobile.origin, mobile.bearing)
            k = kappa(stationary.origin, mobile.origin, p)
        except NoFix as exc:
            return self._hold(now, str(exc))
        if self.last is not None and self.last.ok and self.last.position is not None:
            dt = max(now - self.last.stamp, 0.0)
            jump = math.dist(p, self.last.position)
            if jump > self.max_speed * dt + self.slack and self._rejected < self.max_rejections:
                self._rejected += 1
                return self._hold(now, f"outlier rejected: fix jumped {jump:.2f} m")
        self._rejected = 0
        estimate = TargetEstimate(
            position=(float(p[0]), float(p[1])),
            stamp=now,
            ok=True,
            kappa=k,
            score=min(stationary.score, mobile.score),
        )
        self.last = estimate
        return estimate
