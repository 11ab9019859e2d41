"""Red-black SOR for ``v`` on the padded grid of :mod:`core.harmonic`, with omega from the masked Jacobi spectrum.

The selectable ``method="sor"`` of :func:`core.harmonic.solve`; its numerical choices are explained in that module's
docstring. Arrays are the solver's padded ``(ny + 2, nx + 2)`` (or larger) grids with a zero border; ``active``
(uint8) marks the goal-connected free cells that are iterated.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from core.harmonic_mg import TINY

# An update below this many rounding errors of the SOR formula (whose terms sum to (2 omega - 1) v) is treated as
# noise and not written.
_STILL_ULPS = 8.0

# Lanczos iterations for rho_J: minimum, maximum, and how often the Ritz value is checked for convergence.
_LANCZOS_MIN = 20
_LANCZOS_MAX = 200
_LANCZOS_STEP = 10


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
def rho_jacobi(active: np.ndarray) -> float:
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
def sor(v: np.ndarray, active: np.ndarray, omega: float, tol: float, max_sweeps: int) -> tuple[int, bool, float]:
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
                        if new < TINY:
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


def omega_from_rho(rho: float) -> float:
    """Young's optimal SOR factor for a consistently ordered matrix with Jacobi spectral radius ``rho``."""
    rho = min(max(rho, 0.0), 1.0 - 1e-12)
    return 2.0 / (1.0 + math.sqrt(1.0 - rho * rho))
