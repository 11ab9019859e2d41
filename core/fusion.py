"""Many observers: the weighted least-squares fix of N bearings, its covariance, and the precision measure κₙ.

All positions are world-frame metres, bearings world-frame radians, standard deviations σ radians.

**Fisher information.** A bearing θᵢ = atan2(p − cᵢ) from an observer at ``cᵢ`` to a point ``p`` at range ``rᵢ``
changes by ``u⊥ᵢ · δp / rᵢ`` when ``p`` moves by ``δp`` (``u⊥ᵢ`` is the unit vector perpendicular to the ray, pointing
counter-clockwise). With independent Gaussian bearing noise of standard deviation ``σᵢ`` the information about ``p``
is::

    I = Σᵢ u⊥ᵢ u⊥ᵢᵀ / (rᵢ² σᵢ²)                                  (1/m²)
    κₙ = det(I)^(-1/2)                                           (m², the area of the 1-sigma error ellipse / π)

``det I`` is computed by the Cauchy-Binet expansion ``det I = Σ_{i<j} sin²(θⱼ − θᵢ) / (rᵢ² σᵢ² rⱼ² σⱼ²)``: a sum of
non-negative terms, so it never cancels to a spurious zero or a negative, and adding an observer can only add terms
(information only grows, κₙ never rises).

**The identity with the paper's κ.** For two observers it is ``det I = sin²γ / (r₁² σ₁² r₂² σ₂²)``, so

    κₙ = σ₁ σ₂ · r₁ r₂ / |sin γ| = σ₁ σ₂ · κ        (κ as ``core.geometry.kappa`` defines it)

and, for equal σ, ``κₙ = σ² κ``: with σ = 1 rad (the paper's "wlog the unit circle") κₙ is exactly κ. Also
``I⁻¹ = σ² J Jᵀ``, the two-camera fix covariance of ``core.estimator.fix_covariance``. Planning uses σ = 1 for
every observer (``PLANNING_SIGMA``), so its κₙ is in the paper's unit, m²/rad², and reduces to κ with one camera.

**The fix.** Each bearing is a line through its observer. The fix is the weighted least-squares point of those
lines in the perpendicular-distance form: it minimises ``Σᵢ wᵢ dᵢ(p)²``, where ``dᵢ(p) = n̂ᵢ · (p − cᵢ)`` is the
distance from ``p`` to line ``i`` (``n̂ᵢ`` its measured normal), with weights ``wᵢ = 1 / (rᵢ² σᵢ²)`` and ``rᵢ`` the
range from ``cᵢ`` to the estimate. The ranges depend on the estimate, so the weights are iterated: start with
``wᵢ = 1/σᵢ²``, solve the (linear, 2x2) problem, recompute the ranges, repeat until the point moves less than
``SETTLE_TOLERANCE`` of the scene's scale (or less than the 2x2 solve's own rounding, which is coarser when the
bearings are near parallel). Why these weights: ``dᵢ / rᵢ = sin(angular residual)``, so the weighted
distance is the bearing error measured in σ, and at the fixed point the estimate is the pseudo-linear
maximum-likelihood one (it differs from the exact angular ML point by O(σ²), second order in the noise). Exact
bearings meet in one point whatever the weights, so the fix is then exact; for two bearings it is
``core.geometry.triangulate``'s point. The covariance reported is ``I⁻¹`` at the fix (the Cramér-Rao bound of the
geometry, as the two-camera estimator uses).

There is no fix (``NoFix``, a ``ValueError``) when fewer than two bearings are given, when every bearing is within
``MIN_SIN_GAMMA`` of parallel to every other (as ``triangulate``), when the estimate lands on an observer, when it
lies behind an observer's ray, or when the information is singular or not finite. Inputs that are not finite, and
standard deviations that are not finite and > 0, are a plain ``ValueError`` naming the input: they are a broken
caller, not geometry.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.angles import wrap_angle
from core.geometry import MIN_RANGE, MIN_SIN_GAMMA, NoFix
from core.grid import GridSpec
from core.messages import Bearing

#: σ (rad) planning uses for every observer: κₙ in m²/rad², and equal to the paper's κ for two observers.
PLANNING_SIGMA = 1.0
#: The iterated fix has settled when a step moves it less than this fraction of the largest range (or of 1 m).
SETTLE_TOLERANCE = 1e-12
#: Rounding of the weighted 2x2 solve, in units of ε · cond(A): the settle test's floor (see ``_weighted_point``).
NOISE_ULPS = 4.0
EPSILON = float(np.finfo(np.float64).eps)
#: The most reweighting steps; the iteration contracts by about the bearing noise per step, so 3-6 are usual.
MAX_ITERATIONS = 100


@dataclass(frozen=True, slots=True)
class Fix:
    """The fused fix of one cycle's bearings.

    ``position`` (world m); ``covariance`` (m², world frame) is ``I⁻¹`` at the fix; ``kappa_n`` (m²) is
    ``det(I)^(-1/2)`` with the bearings' own σ; ``observers`` names the cameras whose bearings were used, in order,
    with their ``shares`` of the information (see :func:`information_shares`, they sum to 1) and ``residuals`` (rad,
    measured bearing minus the bearing to the fix). ``iterations`` is the number of weighted solves.
    """

    position: tuple[float, float]
    covariance: tuple[tuple[float, float], tuple[float, float]]
    kappa_n: float
    observers: tuple[str, ...]
    shares: tuple[float, ...]
    residuals: tuple[float, ...]
    iterations: int

    @property
    def z(self) -> np.ndarray:
        """The position as float64 (2,)."""
        return np.array(self.position, dtype=np.float64)

    @property
    def R(self) -> np.ndarray:
        """The covariance as float64 (2, 2)."""
        return np.array(self.covariance, dtype=np.float64)


# --------------------------------------------------------------------------------------------------------------------
# Checking inputs


def _origins(origins: np.ndarray | Sequence[tuple[float, float]]) -> np.ndarray:
    """``origins`` as finite float64 (N, 2), or ValueError."""
    try:
        array = np.asarray(origins, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"observer origins must be (x, y) pairs in metres, got {origins!r}") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"observer origins must have shape (N, 2), got {array.shape}")
    if not np.isfinite(array).all():
        bad = int(np.flatnonzero(~np.isfinite(array).all(axis=1))[0])
        raise ValueError(f"observer {bad}'s origin must be finite, got {tuple(array[bad])}")
    return array


def _sigmas(sigmas: float | Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    """``sigmas`` (one for all, or one per observer) as float64 (n,), each finite and > 0, or ValueError."""
    try:
        array = np.broadcast_to(np.asarray(sigmas, dtype=np.float64), (n,))
    except (TypeError, ValueError):
        raise ValueError(f"sigmas must be one number or {n} numbers (rad), got {sigmas!r}") from None
    bad = np.flatnonzero(~(np.isfinite(array) & (array > 0.0)))
    if bad.size:
        raise ValueError(f"sigma of observer {int(bad[0])} must be a finite number > 0 rad, got {array[bad[0]]}")
    return np.array(array)


def _point(target: np.ndarray | tuple[float, float], name: str = "target") -> np.ndarray:
    try:
        p = np.asarray(target, dtype=np.float64).reshape(2)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (x, y) pair in metres, got {target!r}") from None
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite, got {tuple(p)}")
    return p


# --------------------------------------------------------------------------------------------------------------------
# Information and κₙ at a known point


def _pair_determinant(rays: np.ndarray, weights: np.ndarray) -> float:
    """``det Σᵢ wᵢ n̂ᵢ n̂ᵢᵀ`` for unit ``rays`` (N, 2) (n̂ᵢ their normals) by Cauchy-Binet: Σ_{i<j} wᵢ wⱼ (rᵢ × rⱼ)²."""
    cross = rays[:, None, 0] * rays[None, :, 1] - rays[:, None, 1] * rays[None, :, 0]
    upper = np.triu(np.outer(weights, weights) * cross**2, k=1)
    return float(upper.sum())


def _max_pair_sin(rays: np.ndarray) -> float:
    """The largest |sin| of the angle between two of the unit ``rays`` (N, 2); 0 for fewer than two."""
    if len(rays) < 2:
        return 0.0
    cross = rays[:, None, 0] * rays[None, :, 1] - rays[:, None, 1] * rays[None, :, 0]
    return float(np.abs(cross).max())


def _rays_to(origins: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays (N, 2) from each origin to ``target`` and the ranges (N,) in metres; NoFix at an observer."""
    d = target[None, :] - origins
    r = np.hypot(d[:, 0], d[:, 1])
    close = np.flatnonzero(r < MIN_RANGE)
    if close.size:
        raise NoFix(f"observer {int(close[0])} is at the target: its bearing is undefined")
    return d / r[:, None], r


def _information_parts(
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
    sigmas: float | Sequence[float] | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(rays (N, 2), weights 1/(r²σ²) (N,), det I)``, checked: NoFix when the bearings do not span the plane."""
    c = _origins(origins)
    s = _sigmas(sigmas, len(c))
    p = _point(target)
    rays, r = _rays_to(c, p)
    if _max_pair_sin(rays) < MIN_SIN_GAMMA:
        raise NoFix("every observer sees the target along one line: the bearings give no fix")
    with np.errstate(over="ignore"):  # a range beyond 1e154 m gives weight 0: singular, reported below
        weights = 1.0 / (r * s) ** 2
    det = _pair_determinant(rays, weights)
    if not (math.isfinite(det) and det > 0.0):
        raise NoFix(f"the bearing information is singular or not finite (det {det:g})")
    return rays, weights, det


def bearing_information(
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
    sigmas: float | Sequence[float] | np.ndarray = PLANNING_SIGMA,
) -> np.ndarray:
    """The Fisher information ``I = Σᵢ u⊥ᵢ u⊥ᵢᵀ / (rᵢ² σᵢ²)`` (1/m², float64 (2, 2)) of bearings from ``origins``
    (world m, (N, 2)) to ``target`` (world m, (2,)), with ``sigmas`` (rad, one or N). NoFix where it is singular."""
    rays, weights, _ = _information_parts(origins, target, sigmas)
    normals = np.stack([-rays[:, 1], rays[:, 0]], axis=1)
    information: np.ndarray = (normals * weights[:, None]).T @ normals
    return information


def kappa_n(
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
    sigmas: float | Sequence[float] | np.ndarray = PLANNING_SIGMA,
) -> float:
    """κₙ = det(I)^(-1/2) (m², with σ in rad; m²/rad² for the default σ = 1) for observers at ``origins`` (world m,
    (N, 2)) seeing ``target`` (world m). Lower is better. For two observers it is ``σ₁σ₂·core.geometry.kappa``.

    Raises NoFix where the information is singular (fewer than two observers, all on one line with the target, an
    observer at the target).
    """
    _, _, det = _information_parts(origins, target, sigmas)
    return 1.0 / math.sqrt(det)


def information_shares(
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
    sigmas: float | Sequence[float] | np.ndarray = PLANNING_SIGMA,
) -> np.ndarray:
    """Each observer's share of the information, float64 (N,), in [0, 1] and summing to 1: ``tr(I⁻¹ Iᵢ) / 2``.

    ``Iᵢ`` is observer ``i``'s term of ``I``; the share is how much of the fix's precision (the trace of
    ``I⁻¹ I = 1``, over both axes) it carries. With two observers each holds exactly 1/2 (each pins the direction
    the other cannot); with more, an observer whose line of sight is redundant holds less. NoFix as ``kappa_n``.
    """
    rays, weights, det = _information_parts(origins, target, sigmas)
    # tr(I⁻¹ wᵢ n̂ᵢn̂ᵢᵀ) = wᵢ n̂ᵢᵀ adj(I) n̂ᵢ / det, and n̂ᵢᵀ adj(I) n̂ᵢ = Σⱼ wⱼ (rayᵢ × rayⱼ)² (no cancellation).
    cross = rays[:, None, 0] * rays[None, :, 1] - rays[:, None, 1] * rays[None, :, 0]
    quad = (cross**2 * weights[None, :]).sum(axis=1)
    shares: np.ndarray = weights * quad / (2.0 * det)
    return shares


def kappa_n_field(
    grid: GridSpec,
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
    sigmas: float | Sequence[float] | np.ndarray = PLANNING_SIGMA,
    mobile_sigma: float = PLANNING_SIGMA,
) -> tuple[np.ndarray, np.ndarray]:
    """κₙ (m²) with one more (mobile) observer placed at every cell centre, the observers at ``origins`` (world m,
    (N, 2), N ≥ 0) fixed, all seeing ``target`` (world m). ``sigmas`` are theirs, ``mobile_sigma`` the mobile one's
    (rad).

    Returns ``(kappa, valid)`` of ``grid.shape``, float64 and bool, as ``core.geometry.kappa_field`` does (with one
    fixed observer and σ = 1 the two are the same field): a cell is invalid where the observers and the mobile one
    there do not span the plane (within ``MIN_SIN_GAMMA``), or where the mobile one would stand within
    ``MIN_RANGE`` of the target; invalid cells hold the largest valid κₙ (1.0 when none is valid). A fixed
    observer at the target raises NoFix.
    """
    c = _origins(np.zeros((0, 2)) if len(origins) == 0 else origins)
    s = _sigmas(sigmas, len(c))
    (mobile,) = _sigmas(mobile_sigma, 1)
    p = _point(target)
    rays, r = _rays_to(c, p)
    weights = 1.0 / (r * s) ** 2
    fixed_det = _pair_determinant(rays, weights)
    fixed_spans = _max_pair_sin(rays) >= MIN_SIN_GAMMA
    xs, ys = grid.cell_centers()
    dx, dy = p[0] - xs, p[1] - ys
    rm = np.hypot(dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux, uy = dx / rm, dy / rm
        w = 1.0 / (rm * mobile) ** 2
        # det(I_fixed + w n̂ n̂ᵀ) = det(I_fixed) + w Σᵢ wᵢ (u × rayᵢ)²: non-negative terms only.
        sin_max = np.zeros(grid.shape)
        added = np.zeros(grid.shape)
        for (rx, ry), wi in zip(rays, weights, strict=True):
            cross = ux * ry - uy * rx
            added += wi * cross**2
            sin_max = np.maximum(sin_max, np.abs(cross))
        det = fixed_det + w * added
        values = 1.0 / np.sqrt(det)
    spans = fixed_spans | (sin_max >= MIN_SIN_GAMMA)
    valid = (rm >= MIN_RANGE) & spans & np.isfinite(values) & (det > 0.0)
    fill = values[valid].max() if valid.any() else 1.0
    return np.where(valid, values, fill), valid


def singular_direction(
    origins: np.ndarray | Sequence[tuple[float, float]],
    target: np.ndarray | tuple[float, float],
) -> tuple[float, float] | None:
    """The unit direction (world) of the line through ``target`` where one more observer adds no fix, or None.

    With the fixed observers at ``origins`` (world m, (N, 2)) all on one line through the target (one stationary
    camera, say), a mobile observer on that line sees along it too and κₙ there is singular: that line is the
    paper's singular line, and this is its direction. When the fixed observers already span the plane, no such
    line exists (None). With no fixed observer every cell is singular; that is None too (there is no line to avoid,
    ``kappa_n_field`` marks every cell invalid).
    """
    c = _origins(np.zeros((0, 2)) if len(origins) == 0 else origins)
    if len(c) == 0:
        return None
    rays, _ = _rays_to(c, _point(target))
    if _max_pair_sin(rays) >= MIN_SIN_GAMMA:
        return None
    return float(rays[0, 0]), float(rays[0, 1])


# --------------------------------------------------------------------------------------------------------------------
# The fix from measured bearings


def fuse(bearings: Sequence[Bearing], sigmas: float | Sequence[float] | np.ndarray) -> Fix:
    """The weighted least-squares fix of ``bearings`` (two or more, world frame) with standard deviations
    ``sigmas`` (rad, one for all or one per bearing). See the module docstring for the method; NoFix when there is
    no fix, ValueError for non-finite input."""
    n = len(bearings)
    if n < 2:
        raise NoFix(f"a fix needs bearings from two observers, got {n}")
    for b in bearings:
        if not math.isfinite(b.bearing):
            raise ValueError(f"the {b.camera} camera's bearing must be finite, got {b.bearing}")
        if not all(math.isfinite(v) for v in b.origin):
            raise ValueError(f"the {b.camera} camera's origin must be finite, got {b.origin}")
    origins = _origins([b.origin for b in bearings])
    s = _sigmas(sigmas, n)
    angles = np.array([b.bearing for b in bearings])
    rays = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if _max_pair_sin(rays) < MIN_SIN_GAMMA:
        raise NoFix("bearings are parallel: no triangulation fix")
    normals = np.stack([-rays[:, 1], rays[:, 0]], axis=1)
    offsets = np.einsum("ij,ij->i", normals, origins)  # n̂ᵢ · cᵢ: line i is {p : n̂ᵢ · p = offsetᵢ}
    scale = max(1.0, float(np.abs(origins).max()))
    weights = 1.0 / s**2
    p, _ = _weighted_point(rays, normals, offsets, weights)
    iterations = 1
    while True:
        ranges = np.hypot(*(p[None, :] - origins).T)
        close = np.flatnonzero(ranges < MIN_RANGE)
        if close.size:
            raise NoFix(f"the fix lies on the {bearings[int(close[0])].camera} camera: its bearing is undefined")
        with np.errstate(over="ignore"):  # as in _information_parts
            weights = 1.0 / (ranges * s) ** 2
        nxt, noise = _weighted_point(rays, normals, offsets, weights)
        iterations += 1
        step = float(np.hypot(*(nxt - p)))
        p = nxt
        # Settled once a step is within the tolerance, or within the solve's own rounding where bearings near
        # parallel make it coarser than that (sin γ = 1e-3 rounds to ~1e-9 of the scene: the steps never shrink).
        if step <= max(SETTLE_TOLERANCE, noise) * max(scale, float(ranges.max())):
            break
        if iterations >= MAX_ITERATIONS:
            raise NoFix(f"the weighted fix did not settle in {MAX_ITERATIONS} steps (last step {step:.3g} m)")
    along = np.einsum("ij,ij->i", rays, p[None, :] - origins)
    behind = np.flatnonzero(along <= 0.0)
    if behind.size:
        raise NoFix(f"the fix lies behind the {bearings[int(behind[0])].camera} camera: no triangulation fix")
    information = bearing_information(origins, p, s)
    covariance = np.linalg.inv(information)
    residuals = tuple(
        float(wrap_angle(b.bearing - math.atan2(p[1] - b.origin[1], p[0] - b.origin[0]))) for b in bearings
    )
    return Fix(
        position=(float(p[0]), float(p[1])),
        covariance=((float(covariance[0, 0]), float(covariance[0, 1])), (float(covariance[1, 0]),
                    float(covariance[1, 1]))),
        kappa_n=kappa_n(origins, p, s),
        observers=tuple(b.camera for b in bearings),
        shares=tuple(float(x) for x in information_shares(origins, p, s)),
        residuals=residuals,
        iterations=iterations,
    )


def _weighted_point(rays: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                    weights: np.ndarray) -> tuple[np.ndarray, float]:
    """The point minimising Σ wᵢ (n̂ᵢ·p − offsetᵢ)²: ``p = adj(A) y / det A`` with ``A = Σ wᵢ n̂ᵢn̂ᵢᵀ``, and the
    relative rounding error of that solve, ``NOISE_ULPS · ε · cond(A)`` (``cond ≈ (tr A)² / det A``).

    ``adj(A) = Σ wᵢ rayᵢ rayᵢᵀ`` (the adjugate of a 2x2 sum of rank-one terms is the sum of the rotated terms) and
    ``det A`` comes from Cauchy-Binet, so neither cancels. NoFix if the weighted lines do not span the plane.
    """
    det = _pair_determinant(rays, weights)
    if not (math.isfinite(det) and det > 0.0):
        raise NoFix(f"the weighted bearings are singular or not finite (det {det:g})")
    adj = (rays * weights[:, None]).T @ rays
    y = (normals * (weights * offsets)[:, None]).sum(axis=0)
    point: np.ndarray = adj @ y / det
    if not np.isfinite(point).all():
        raise NoFix("the weighted fix is not finite")
    return point, NOISE_ULPS * EPSILON * float(weights.sum()) ** 2 / det
