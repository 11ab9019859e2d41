"""Harmonic potentials on occupancy grids, solved for v = 1 - phi to full relative precision.

Problem
-------
On the FREE cells of an int8 label map (``core.grid``: FREE, OBSTACLE, GOAL; arrays indexed ``[iy, ix]``) solve the
5-point Laplace equation with Dirichlet values at every non-free cell: ``phi = 1`` on obstacles and ``phi = 0`` on
goals, the paper's convention. Cells outside the grid count as obstacles, so the map border is a wall.

Why v, and why the solver looks the way it does
-----------------------------------------------
* ``phi`` sits just below 1 far from the goal; on an office map of 32-cell rooms ``1 - phi`` falls by ~2.5 decades
  per room, far below float64 resolution at 1.0. So the unknown is ``v = 1 - phi`` (goal 1, obstacle 0), whose
  floating point is relative near 0. ``phi`` is derived from ``v`` and may round to exactly 1.0; ``v`` is the field
  to descend on.
* Because ``v`` spans hundreds of decades, accuracy and convergence are measured *relatively*, cell by cell: the
  solver stops when no cell changed by more than ``tol`` times its own value in a sweep. A cell still at 0 that
  becomes positive has an infinite relative change, so the test cannot pass before the solution front has reached
  every goal-connected cell; no separate sweep floor is needed for information to cross the grid.
* The iteration is red-black SOR (consistently ordered, so Young's theory applies) with ``omega`` from the Jacobi
  spectral radius of the *masked* operator, ``omega = 2 / (1 + sqrt(1 - rho_J**2))``. ``rho_J`` is the largest
  eigenvalue of the (symmetric) masked Jacobi matrix, found by a short Lanczos run that costs a few dozen sweeps.
  Obstacles make it markedly smaller than for an empty box, and the textbook omega of the box is not just slower
  here: on the 256**2 office map it never met the relative test (still 7 decades off after 6000 sweeps), while the
  estimated omega (1.83) converges in ~530 sweeps.
* Over-relaxation has two known failure modes on ``v``, and both are removed:

  - *Overshoot below zero.* A cell may never lose more than half its value in one update (projection onto
    ``[v_old / 2, 1]``). Positive values stay positive, the bound is inactive at the solution, and fixed points of
    the projected iteration are exactly the solution, so it only affects the transient.
  - *A rounding-noise floor.* Converged cells keep flipping by an ulp each sweep. SOR's error propagator has
    negative entries, so it carries such noise from large-v regions into regions with v 100 decades smaller
    without the attenuation the true solution has there; measured on the 1024**2 office map this left ~10 decades
    of error at omega = 1.8 however long it ran. Updates smaller than a few ulps (``_STILL_ULPS``) are therefore not
    written: converged regions become exactly stationary, the noise source disappears, and the far field
    converges to ~1e-13 relative error (the cost is a residual of a few ulps per cell, the same as rounding).

* Free cells in a component that contains no goal get ``v = 0`` (``phi = 1``) exactly and are not iterated (a
  flood fill from the goals finds them), so they can neither stall the stopping test nor count as a failure.

Guarantees of a converged field (``converged=True``): ``0 <= v <= 1``; ``v > 0`` on every goal-connected free cell
whose exact value is above ~1e-300 (float64 underflow below that); ``v`` agrees with a direct solve to a relative
error of about ``tol / (1 - (omega - 1))`` per cell; hence every goal-connected free cell has a 4-neighbour with
strictly larger ``v`` wherever the exact field's neighbour gap exceeds that error (always, near walls, where it is
at least a third of the cell's value).

Cost, and what a warm start can and cannot save
-----------------------------------------------
Relative accuracy everywhere costs more sweeps than the usual absolute test (max-update < 1e-8), which leaves the
far field of an office map meaningless: a relative error injected near the goal travels outwards as a signed SOR
transient before it decays, so the far field is final only once that transient has crossed the map. Moving the goal
changes every far-field value by a finite factor, so a warm start after a goal move saves only a few per cent of
the sweeps; re-solving an unchanged map from its previous field takes 1-16 sweeps (measured, 64**2 to 256**2).
Point iterations that contract relative errors monotonically (Gauss-Seidel, omega <= 1) were measured too: they are
10x slower.

Warm starts
-----------
``init`` (a previous :class:`HarmonicField`, or its ``v`` array) only seeds the iteration. Its values are used on the
cells that are free and goal-connected *now*; cells that are now obstacles, goals or cut off from every goal are
reset to their exact values (0, 1, 0), and seeded values are clipped to ``[0, 1]``. Nothing in the solver relies on
starting below the solution (it is not a monotone-from-below scheme), and the stopping test is the same relative
per-cell test as for a cold start, so a stale or even wildly wrong seed can only cost sweeps, never change the
answer beyond ``tol``. A seed with NaN or inf on a free cell is rejected: it would mean the caller's state is
corrupt, and silently discarding it would hide that.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np

from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE

# An update below this many rounding errors of the SOR formula (whose terms sum to (2 omega - 1) v) is treated as
# noise and not written.
_STILL_ULPS = 8.0

# Values below this are flushed to 0: subnormal arithmetic is ~10x slower, and the cold-start front would otherwise
# drag a tail of subnormals across the grid. It is the documented floor of v.
_TINY = 1e-300

# Lanczos iterations for rho_J: minimum, maximum, and how often the Ritz value is checked for convergence.
_LANCZOS_MIN = 20
_LANCZOS_MAX = 200
_LANCZOS_STEP = 10


@dataclass(frozen=True, slots=True)
class HarmonicField:
    """A solved harmonic potential on a ``(ny, nx)`` grid.

    ``phi``: float64 ``(ny, nx)``, paper convention, 1 at obstacles and 0 at goals; far from goals it rounds to 1.0.
    ``v``: float64 ``(ny, nx)``, ``1 - phi`` without cancellation: 1 at goals, 0 at obstacles and at free cells with
    no goal in their component, strictly positive elsewhere (down to ~1e-300). Descend on this one.
    ``sweeps``: red-black SOR sweeps performed (each updates every free cell once).
    ``converged``: the relative stopping test passed (never true if a value is NaN).
    ``omega``: the relaxation factor used. ``max_update``: the largest relative change ``|dv| / v`` in the last sweep.
    ``seconds``: wall time of the solve, including the omega estimate. ``warm``: whether ``init`` seeded it.
    """

    phi: np.ndarray
    v: np.ndarray
    sweeps: int
    converged: bool
    omega: float
    max_update: float
    seconds: float
    warm: bool


@numba.njit(cache=True, nogil=True)
def _setup(labels: np.ndarray, v: np.ndarray, active: np.ndarray) -> int:
    """Write Dirichlet values into the padded ``v`` and mark goal-connected free cells in ``active``.

    ``labels`` is ``(ny, nx)``; ``v`` and ``active`` are ``(ny + 2, nx + 2)`` with a zero (obstacle) border, and
    ``v`` already holds the seed on free cells. Free cells with no goal in their 4-connected component are set to 0.
    Returns the number of active cells.
    """
    ny, nx = labels.shape
    stack = np.empty(ny * nx, dtype=np.int64)
    top = 0
    for iy in range(ny):
        for ix in range(nx):
            active[iy + 1, ix + 1] = 0
            lab = labels[iy, ix]
            if lab == GOAL:
                v[iy + 1, ix + 1] = 1.0
                stack[top] = iy * nx + ix
                top += 1
            elif lab != FREE:
                v[iy + 1, ix + 1] = 0.0
    n_active = 0
    while top > 0:
        top -= 1
        k = stack[top]
        iy = k // nx
        ix = k - iy * nx
        for d in range(4):
            jy = iy + (d == 0) - (d == 1)
            jx = ix + (d == 2) - (d == 3)
            if 0 <= jy < ny and 0 <= jx < nx and labels[jy, jx] == FREE and active[jy + 1, jx + 1] == 0:
                active[jy + 1, jx + 1] = 1
                n_active += 1
                stack[top] = jy * nx + jx
                top += 1
    for iy in range(ny):
        for ix in range(nx):
            if labels[iy, ix] == FREE and active[iy + 1, ix + 1] == 0:
                v[iy + 1, ix + 1] = 0.0
    return n_active


@numba.njit(cache=True, nogil=True)
def _jacobi_matvec(x: np.ndarray, active: np.ndarray, y: np.ndarray) -> None:
    """``y = J x`` for the masked Jacobi matrix: a quarter of the sum of the active 4-neighbours, on active cells."""
    ny = x.shape[0] - 2
    nx = x.shape[1] - 2
    for iy in range(1, ny + 1):
        for ix in range(1, nx + 1):
            if active[iy, ix]:
                y[iy, ix] = 0.25 * (x[iy - 1, ix] + x[iy + 1, ix] + x[iy, ix - 1] + x[iy, ix + 1])


@numba.njit(cache=True, nogil=True)
def _top_eigenvalue(alpha: np.ndarray, beta: np.ndarray, m: int) -> float:
    """Largest eigenvalue of the ``m x m`` symmetric tridiagonal (``alpha`` diagonal, ``beta`` off-diagonal).

    Bisection on the Sturm count: the Jacobi spectrum lies in [-1, 1], so 60 halvings reach float64 resolution.
    """
    lo = -1.0
    hi = 1.0
    for _ in range(60):
        x = 0.5 * (lo + hi)
        above = 0
        d = 1.0
        for i in range(m):
            off = beta[i - 1] * beta[i - 1] if i > 0 else 0.0
            d = alpha[i] - x - (off / d if d != 0.0 else off / 1e-300)
            if d > 0.0:
                above += 1
        if above > 0:
            lo = x
        else:
            hi = x
    return lo


@numba.njit(cache=True, nogil=True)
def _rho_jacobi(active: np.ndarray) -> float:
    """Spectral radius of the masked Jacobi matrix (a quarter of the active-cell adjacency) by Lanczos.

    Starts from the all-ones vector on active cells, which overlaps the positive Perron vector. No
    reorthogonalisation: only the extreme Ritz value is wanted, and ghost copies do not move it. Stops once
    ``1 - rho`` changes by less than 2 % over ``_LANCZOS_STEP`` steps, since omega depends on ``sqrt(1 - rho)``.
    """
    shape = active.shape
    q = np.zeros(shape)
    q_prev = np.zeros(shape)
    w = np.zeros(shape)
    alpha = np.zeros(_LANCZOS_MAX)
    beta = np.zeros(_LANCZOS_MAX)
    n = 0
    for iy in range(shape[0]):
        for ix in range(shape[1]):
            if active[iy, ix]:
                q[iy, ix] = 1.0
                n += 1
    if n == 0:
        return 0.0
    q /= math.sqrt(n)
    b_prev = 0.0
    gap_prev = np.inf
    rho = 0.0
    for k in range(_LANCZOS_MAX):
        _jacobi_matvec(q, active, w)
        a = 0.0
        for iy in range(shape[0]):
            for ix in range(shape[1]):
                a += w[iy, ix] * q[iy, ix]
        b = 0.0
        for iy in range(shape[0]):
            for ix in range(shape[1]):
                t = w[iy, ix] - a * q[iy, ix] - b_prev * q_prev[iy, ix]
                w[iy, ix] = t
                b += t * t
        b = math.sqrt(b)
        alpha[k] = a
        beta[k] = b
        exhausted = b <= 1e-12
        if exhausted or (k + 1 >= _LANCZOS_MIN and (k + 1) % _LANCZOS_STEP == 0):
            rho = _top_eigenvalue(alpha, beta, k + 1)
            gap = 1.0 - rho
            if exhausted or abs(gap_prev - gap) <= 0.02 * gap:
                return rho
            gap_prev = gap
        for iy in range(shape[0]):
            for ix in range(shape[1]):
                q_prev[iy, ix] = q[iy, ix]
                q[iy, ix] = w[iy, ix] / b
        b_prev = b
    return rho


@numba.njit(cache=True, nogil=True)
def _sor(v: np.ndarray, active: np.ndarray, omega: float, tol: float, max_sweeps: int) -> tuple[int, bool, float]:
    """Red-black SOR on the padded ``v`` over active cells until every relative update is ``<= tol``.

    Returns ``(sweeps, converged, max_update)``; ``max_update`` is the largest ``|dv| / v`` of the last sweep. NaN
    never passes the test (comparisons are written so that NaN fails them).
    """
    ny = v.shape[0] - 2
    nx = v.shape[1] - 2
    w4 = 0.25 * omega
    keep = 1.0 - omega
    still = _STILL_ULPS * np.finfo(np.float64).eps * (2.0 * omega - 1.0)
    worst = np.inf
    for sweep in range(max_sweeps):
        ok = True
        worst = 0.0
        for color in range(2):
            for iy in range(1, ny + 1):
                for ix in range(1 + ((iy + color) & 1), nx + 1, 2):
                    if active[iy, ix]:
                        old = v[iy, ix]
                        new = keep * old + w4 * (v[iy - 1, ix] + v[iy + 1, ix] + v[iy, ix - 1] + v[iy, ix + 1])
                        if new < 0.5 * old:
                            new = 0.5 * old
                        elif new > 1.0:
                            new = 1.0
                        if new < _TINY:
                            new = 0.0
                        d = abs(new - old)
                        if d <= still * old:
                            continue
                        v[iy, ix] = new
                        if not (d <= tol * new):
                            ok = False
                        if not (d <= worst * new):
                            worst = d / new if new > 0.0 else np.inf
        if ok:
            return sweep + 1, True, worst
    return max_sweeps, False, worst


def _omega_from_rho(rho: float) -> float:
    """Young's optimal SOR factor for a consistently ordered matrix with Jacobi spectral radius ``rho``."""
    rho = min(max(rho, 0.0), 1.0 - 1e-12)
    return 2.0 / (1.0 + math.sqrt(1.0 - rho * rho))


def _default_max_sweeps(shape: tuple[int, int]) -> int:
    # The solution front crosses about two cells per red-black sweep, and the far field of an office map converges
    # only after it has arrived, so the budget scales with the grid's perimeter rather than its area.
    return 20 * (shape[0] + shape[1]) + 2000


def solve(
    labels: np.ndarray,
    *,
    init: HarmonicField | np.ndarray | None = None,
    tol: float = 1e-8,
    max_sweeps: int | None = None,
    omega: float | None = None,
) -> HarmonicField:
    """Solve Laplace's equation on the free cells of ``labels`` for ``v = 1 - phi`` (see the module docstring).

    ``labels``: int8 ``(ny, nx)`` with FREE / OBSTACLE / GOAL, indexed ``[iy, ix]``; outside the grid is obstacle.
    ``init``: a previous :class:`HarmonicField` or a float ``v`` array ``(ny, nx)`` to warm-start from (default None,
    a cold start from ``v = 0``). Only its values on cells that are free and goal-connected now are used, clipped to
    ``[0, 1]``; it must be finite there (ValueError otherwise). If it is a HarmonicField and ``omega`` is None, its
    ``omega`` is reused, which skips the Lanczos estimate (the map changes little between planning cycles).
    ``tol``: relative stopping tolerance (default 1e-8): stop after the first sweep in which every cell changed by
    at most ``tol * v``. The per-cell relative error is then about ``tol / (2 - omega)``. Must be in [1e-14, 1).
    ``max_sweeps``: sweep budget (default None: ``20 * (ny + nx) + 2000``). Hitting it gives ``converged=False``.
    ``omega``: SOR factor in (0, 2) (default None: Young's optimum from the masked operator's Jacobi spectral radius).
    """
    t0 = time.perf_counter()
    labels = np.asarray(labels)
    if labels.dtype != LABEL_DTYPE:
        raise ValueError(f"harmonic.solve: labels must be int8 (FREE/OBSTACLE/GOAL), got dtype {labels.dtype}")
    if labels.ndim != 2:
        raise ValueError(f"harmonic.solve: labels must be 2-D (ny, nx), got shape {labels.shape}")
    if not np.isin(labels, (FREE, OBSTACLE, GOAL)).all():
        raise ValueError("harmonic.solve: labels may only hold FREE (0), OBSTACLE (1) or GOAL (2)")
    if not (1e-14 <= tol < 1.0):
        raise ValueError(f"harmonic.solve: tol must be in [1e-14, 1), got {tol}")
    if omega is not None and not (0.0 < omega < 2.0):
        raise ValueError(f"harmonic.solve: omega must be in (0, 2), got {omega}")
    if max_sweeps is None:
        max_sweeps = _default_max_sweeps(labels.shape)
    elif max_sweeps < 0:
        raise ValueError(f"harmonic.solve: max_sweeps must be >= 0, got {max_sweeps}")
    labels = np.ascontiguousarray(labels)
    ny, nx = labels.shape

    v = np.zeros((ny + 2, nx + 2))
    warm = init is not None
    if warm:
        if isinstance(init, HarmonicField):
            seed = init.v
            if omega is None:
                omega = init.omega
        else:
            seed = np.asarray(init, dtype=np.float64)
        if seed.shape != labels.shape:
            raise ValueError(f"harmonic.solve: init has shape {seed.shape}, labels have {labels.shape}")
        if not np.isfinite(seed[labels == FREE]).all():
            raise ValueError("harmonic.solve: init holds NaN or inf on free cells")
        v[1:-1, 1:-1] = np.clip(seed, 0.0, 1.0)
    active = np.zeros((ny + 2, nx + 2), dtype=np.uint8)
    n_active = _setup(labels, v, active)

    if omega is None:
        omega = _omega_from_rho(_rho_jacobi(active)) if n_active else 1.0
    sweeps, converged, max_update = (0, True, 0.0) if n_active == 0 else _sor(v, active, omega, tol, max_sweeps)

    v = np.ascontiguousarray(v[1:-1, 1:-1])
    v.setflags(write=False)
    phi = 1.0 - v
    phi.setflags(write=False)
    return HarmonicField(
        phi=phi,
        v=v,
        sweeps=int(sweeps),
        converged=bool(converged),
        omega=float(omega),
        max_update=float(max_update),
        seconds=time.perf_counter() - t0,
        warm=warm,
    )


def warmup() -> None:
    """JIT-compile (or load from the numba cache) every kernel on a tiny grid, so no compilation happens later."""
    labels = np.zeros((6, 6), dtype=LABEL_DTYPE)
    labels[2, 3] = OBSTACLE
    labels[4, 4] = GOAL
    field = solve(labels)
    solve(labels, init=field)
