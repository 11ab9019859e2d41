"""Angles: the one wrapping convention of core/ and drivers/.

A wrapped angle (rad) lies in (−π, π], the range of ``math.atan2``: a bearing computed with atan2 is already
wrapped, and wrapping any angle twice changes nothing. Every heading, yaw and bearing difference in the package is
wrapped with :func:`wrap_angle`; nothing wraps with ``%``, ``math.remainder`` or ``atan2(sin, cos)`` of its own (each
of those gives a different range or rounds small angles away).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import NDArray

#: One full turn (rad).
TAU = math.tau


@overload
def wrap_angle(angle: float) -> float: ...


@overload
def wrap_angle(angle: NDArray[np.float64]) -> NDArray[np.float64]: ...


def wrap_angle(angle: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """``angle`` (rad, any shape) moved by whole turns into (−π, π]; a float for a scalar, else an array.

    An angle already in range comes back bit for bit (whole turns are removed only when there is one to remove, so
    1e-20 rad stays 1e-20 rad); −π becomes π. A non-finite angle becomes NaN. Scalars take a plain-float path (the
    control loops wrap one angle at a time; numpy's call overhead is 20x the arithmetic) with the same operations in
    the same order, so both paths give the same bits.
    """
    if isinstance(angle, (int, float)):  # numpy's float64 is a float too
        scalar = float(angle)
        if not math.isfinite(scalar):
            return math.nan
        return _into_range(scalar - round(scalar / TAU) * TAU)
    a = np.asarray(angle, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # inf - inf: a non-finite angle is documented to give NaN
        # round(a / TAU) is 0 on [-π, π] (half to even at ±0.5), so an in-range angle is returned unchanged.
        wrapped = a - np.round(a / TAU) * TAU
    # Outside that, the subtraction rounds, and can land on or just past -π or π: shift those ends by one turn.
    wrapped = np.where(wrapped <= -math.pi, wrapped + TAU, wrapped)
    wrapped = np.where(wrapped > math.pi, wrapped - TAU, wrapped)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def _into_range(a: float) -> float:
    """``a`` (rad, within one ulp-sized step of (−π, π]) shifted by a turn where rounding left it on or past an end."""
    if a <= -math.pi:
        return a + TAU
    if a > math.pi:
        return a - TAU
    return a
