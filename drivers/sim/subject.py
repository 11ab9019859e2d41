"""The subject's scripted walk: a polyline at constant speed after a start delay, then standing at the end."""

from __future__ import annotations

import math

import numpy as np

from core.scene import SubjectSpec


class SubjectWalk:
    """Position of the subject (world m) as a function of time (s)."""

    def __init__(self, spec: SubjectSpec):
        self.spec = spec
        self.points = np.asarray(spec.waypoints, dtype=np.float64)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1) if len(self.points) > 1 else np.zeros(0)
        self.cumulative = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cumulative[-1])

    @property
    def end_time(self) -> float:
        """Time (s) at which the subject reaches the last waypoint and stands still."""
        return self.spec.start_delay + self.length / self.spec.speed

    def position(self, t: float) -> tuple[float, float]:
        s = min(max(t - self.spec.start_delay, 0.0) * self.spec.speed, self.length)
        if self.length == 0.0:
            return (float(self.points[0, 0]), float(self.points[0, 1]))
        k = int(np.searchsorted(self.cumulative, s, side="right") - 1)
        k = min(k, len(self.points) - 2)
        span = self.cumulative[k + 1] - self.cumulative[k]
        f = 0.0 if span == 0.0 else (s - self.cumulative[k]) / span
        p = self.points[k] + f * (self.points[k + 1] - self.points[k])
        return (float(p[0]), float(p[1]))

    def heading(self, t: float) -> float:
        """Walking direction (rad, world) at time ``t``; the last segment's direction once standing."""
        a = np.asarray(self.position(max(t - 0.05, 0.0)))
        b = np.asarray(self.position(t + 0.05))
        if np.allclose(a, b):
            d = self.points[-1] - self.points[-2] if len(self.points) > 1 else np.array([1.0, 0.0])
        else:
            d = b - a
        return math.atan2(d[1], d[0])
