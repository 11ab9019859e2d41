"""Multiplicative aggregation multigrid for ``v`` on the padded grid of :mod:`core.harmonic` (see its docstring).

Every level holds the equation ``d_i u_i = wu_i u_up + wd_i u_down + wl_i u_left + wr_i u_right + g_i`` on a padded
``(my + 2, mx + 2)`` grid (border and inactive cells have zero coefficients and ``u = 0``), with ``d_i = leak_i +``
the couplings *out of* ``i`` into its neighbours' equations, so every coefficient is a sum of positive terms (coarse
levels store ``1 / d``). Level 0 is the fine grid itself and is never stored in that form: its couplings are the
``active`` mask (1 between active 4-neighbours), ``d = 4``, and inactive cells hold their Dirichlet values in ``v``
(1 on goals, 0 on walls and cut-off cells). Level ``l + 1`` aggregates the 2x2 blocks
of level ``l``: with ``u_k = x_k y_B`` for the cells ``k`` of block ``B`` and ``x`` the current level-``l`` iterate,
summing the block's equations gives the coarse equation for ``y``, whose coefficients are sums of ``x``-weighted
fine coefficients (no differences, so no cancellation however many decades ``x`` spans).
"""

from __future__ import annotations

import numba
import numpy as np
from numba.typed import List

# Values below this are flushed to 0 (subnormal arithmetic is ~10x slower); it is the documented floor of v.
TINY = 1e-300

# A coarse correction between two values below this is not applied (see _correct_fine): 20 decades above the floor.
CORRECTED_FLOOR = 1e-280

# Rows of a coarse level's coefficient array.
# INV is the reciprocal of the diagonal (0 on inactive cells): the smoother multiplies instead of dividing.
INV, LEAK, WU, WD, WL, WR, G = range(7)

# The fine-level correction is raised to this power (see core.harmonic: block corrections under-correct), and the
# coarse levels' corrections to a smaller one (under-corrections compound over the levels).
FINE_POWER = 1.6
COARSE_POWER = 1.5
# Cycles of the next coarser level per cycle of a level: 2 is a W-cycle (and what the K-cycle step combines).
GAMMA = 2
# The coarsest level (at most 2x2) is smoothed to this relative change, in at most this many sweeps.
COARSEST_TOL = 1e-12
COARSEST_SWEEPS = 100
# Local relaxation (see core.harmonic): every cycle but a cold first one begins with this many Gauss-Seidel sweeps
# over the active cells within this Chebyshev radius (cells) of a goal or of a cell whose label changed since the
# seed, unless more than 1 / LOCAL_SHARE of the active cells are that near.
LOCAL_RADIUS = 8
LOCAL_SWEEPS = 8
LOCAL_SHARE = 16
# The box of a warm start (see core.harmonic, "Warm starts"): after the first cycle, the active cells that it moved by
# more than the tolerance span a box, grown by BOX_MARGIN cells; if that box holds at most BOX_SHARE of the grid,
# cycles run on the box alone before the full cycles that test every cell.
BOX_MARGIN = 16
BOX_SHARE = 0.5


@numba.njit(cache=True, nogil=True)
def padded_shape(ny: int, nx: int) -> tuple[int, int]:
    """Storage shape of a level with ``(ny, nx)`` cells: a one-cell border, interior rounded up to even sizes.

    The even interior means every 2x2 block and the edge cells beside it exist in storage, so the restriction needs
    no bounds tests.
    """
    return ny + 2 + (ny & 1), nx + 2 + (nx & 1)


@numba.njit(cache=True, nogil=True)
def _blocks(fine: np.ndarray) -> tuple[int, int]:
    """Blocks of the next coarser level, from the finer level's storage: its even interior, halved.

    A coarser level's own storage may be one row or column larger (rounded up to even for *its* blocks), so block
    loops take their range from here, never from the coarse array.
    """
    return (fine.shape[0] - 2) // 2, (fine.shape[1] - 2) // 2


@numba.njit(cache=True, nogil=True)
def _fine_row(v: np.ndarray, active: np.ndarray, iy: int, first: int, worst: float) -> float:
    """Gauss-Seidel update of every second cell of fine row ``iy`` from column ``first``; returns the running
    largest relative change ``|dv| / max(v_new, TINY)`` (a cell revived from 0 counts as at least 1, one flushed to
    0 from below ``TINY`` as none, a NaN before or after as inf)."""
    for ix in range(first, v.shape[1] - 1, 2):
        if active[iy, ix]:
            old = v[iy, ix]
            new = 0.25 * (v[iy - 1, ix] + v[iy + 1, ix] + v[iy, ix - 1] + v[iy, ix + 1])
            if new < TINY:
                new = 0.0
            v[iy, ix] = new
            d = abs(new - old)
            if not (d <= worst * max(new, TINY)):
                worst = d / max(new, TINY) if d == d else np.inf
    return worst


@numba.njit(cache=True, nogil=True)
def _fine_smooth(v: np.ndarray, active: np.ndarray, sweeps: int) -> float:
    """``sweeps`` red-black Gauss-Seidel sweeps of the fine level; returns the largest relative change of the last.

    Each sweep is one pass over memory: the red cells of row ``iy``, then the black cells of row ``iy - 1``, whose
    red neighbours are all new by then, which gives exactly the result of two half-sweeps.
    """
    ny = v.shape[0] - 2
    worst = 0.0
    for _ in range(sweeps):
        worst = 0.0
        for iy in range(1, ny + 2):
            if iy <= ny:
                worst = _fine_row(v, active, iy, 1 + (iy & 1), worst)
            if iy >= 2:
                worst = _fine_row(v, active, iy - 1, 1 + (iy & 1), worst)
    return worst


@numba.njit(cache=True, nogil=True)
def _near_along_rows(mark: np.ndarray, radius: int, out: np.ndarray) -> None:
    """``out[iy, ix] = 1`` where a nonzero ``mark`` lies in row ``iy`` within ``radius`` columns of ``ix``, else 0."""
    nx = mark.shape[1]
    for iy in range(mark.shape[0]):
        last = -radius - 1
        for ix in range(nx):
            if mark[iy, ix]:
                last = ix
            out[iy, ix] = ix - last <= radius
        last = nx + radius
        for ix in range(nx - 1, -1, -1):
            if mark[iy, ix]:
                last = ix
            if last - ix <= radius:
                out[iy, ix] = 1


@numba.njit(cache=True, nogil=True)
def hot_cells(active: np.ndarray, source: np.ndarray, level: int, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """The active cells within Chebyshev distance ``radius`` of a cell with ``source >= level`` (both padded arrays).

    Returns ``(rows, cols)``, int64 arrays of padded indices in row-major order, the order of the local sweeps. The
    square neighbourhood is two separable passes (along rows, then along columns of the transposed result).
    """
    mark = (source >= level).astype(np.uint8)
    along = np.empty_like(mark)
    _near_along_rows(mark, radius, along)
    near = np.empty((mark.shape[1], mark.shape[0]), dtype=np.uint8)
    _near_along_rows(along.T.copy(), radius, near)
    count = 0
    for iy in range(active.shape[0]):
        for ix in range(active.shape[1]):
            if active[iy, ix] and near[ix, iy]:
                count += 1
    rows = np.empty(count, dtype=np.int64)
    cols = np.empty(count, dtype=np.int64)
    k = 0
    for iy in range(active.shape[0]):
        for ix in range(active.shape[1]):
            if active[iy, ix] and near[ix, iy]:
                rows[k] = iy
                cols[k] = ix
                k += 1
    return rows, cols


@numba.njit(cache=True, nogil=True)
def _local_smooth(v: np.ndarray, rows: np.ndarray, cols: np.ndarray, sweeps: int, start: np.ndarray) -> float:
    """``sweeps`` Gauss-Seidel sweeps over the listed (active) cells, in list order; returns the largest relative
    change of a cell over all of them together (``start``: scratch, one value per listed cell).

    Any order is a Gauss-Seidel method with a nonnegative error propagator, so this keeps every property of the
    red-black smoother (values in [0, 1], positivity, the exact solution as the only fixed point).
    """
    n = rows.size
    if n == 0 or sweeps == 0:
        return 0.0
    for k in range(n):
        start[k] = v[rows[k], cols[k]]
    for _ in range(sweeps):
        for k in range(n):
            iy = rows[k]
            ix = cols[k]
            new = 0.25 * (v[iy - 1, ix] + v[iy + 1, ix] + v[iy, ix - 1] + v[iy, ix + 1])
            if new < TINY:  # written so that NaN is kept (and then fails the stopping test), not flushed
                new = 0.0
            v[iy, ix] = new
    worst = 0.0
    for k in range(n):
        new = v[rows[k], cols[k]]
        d = abs(new - start[k])
        if not (d <= worst * max(new, TINY)):
            worst = d / max(new, TINY) if d == d else np.inf
    return worst


@numba.njit(cache=True, nogil=True)
def _coarse_row(u: np.ndarray, c: np.ndarray, iy: int, first: int, worst: float) -> float:
    """Gauss-Seidel update of every second cell of coarse row ``iy`` from column ``first``; running largest
    relative change (a NaN before or after, or a cell at 0, counts as inf)."""
    for ix in range(first, u.shape[1] - 1, 2):
        inv = c[INV, iy, ix]
        if inv > 0.0:
            old = u[iy, ix]
            new = (
                c[WU, iy, ix] * u[iy - 1, ix]
                + c[WD, iy, ix] * u[iy + 1, ix]
                + c[WL, iy, ix] * u[iy, ix - 1]
                + c[WR, iy, ix] * u[iy, ix + 1]
                + c[G, iy, ix]
            ) * inv
            u[iy, ix] = new
            d = abs(new - old)
            if not (d <= worst * new):
                worst = d / new if new > 0.0 and d == d else np.inf
    return worst


@numba.njit(cache=True, nogil=True)
def _smooth(u: np.ndarray, c: np.ndarray, sweeps: int) -> float:
    """``sweeps`` red-black Gauss-Seidel sweeps of a coarse level (``c``: its coefficients), each one pass over
    memory as in :func:`_fine_smooth`; returns the largest relative change of the last."""
    ny = u.shape[0] - 2
    worst = 0.0
    for _ in range(sweeps):
        worst = 0.0
        for iy in range(1, ny + 2):
            if iy <= ny:
                worst = _coarse_row(u, c, iy, 1 + (iy & 1), worst)
            if iy >= 2:
                worst = _coarse_row(u, c, iy - 1, 1 + (iy & 1), worst)
    return worst


@numba.njit(cache=True, nogil=True)
def _restrict_fine(v: np.ndarray, active: np.ndarray, g1: np.ndarray, c: np.ndarray, y: np.ndarray) -> None:
    """Level-1 coefficients ``c`` from the fine iterate ``v``; ``g1`` is the constant level-1 right side; ``y = 1``.

    Fine couplings are 1 between active 4-neighbours, and a fine cell's leak is ``4 -`` its active neighbours (the
    part of its diagonal that goes to goals, walls and cut-off cells).
    """
    my, mx = _blocks(v)
    for by in range(1, my + 1):
        r0 = 2 * by - 1
        r1 = r0 + 1
        for bx in range(1, mx + 1):
            c0 = 2 * bx - 1
            c1 = c0 + 1
            leak = 0.0
            into = 0.0  # couplings from the block's cells into neighbouring blocks' equations
            for r in (r0, r1):
                for col in (c0, c1):
                    if active[r, col]:
                        n = active[r - 1, col] + active[r + 1, col] + active[r, col - 1] + active[r, col + 1]
                        leak += (4.0 - n) * v[r, col]
            wu = 0.0
            wd = 0.0
            wl = 0.0
            wr = 0.0
            for col in (c0, c1):
                if active[r0, col] and active[r0 - 1, col]:
                    wu += v[r0 - 1, col]
                    into += v[r0, col]
                if active[r1, col] and active[r1 + 1, col]:
                    wd += v[r1 + 1, col]
                    into += v[r1, col]
            for r in (r0, r1):
                if active[r, c0] and active[r, c0 - 1]:
                    wl += v[r, c0 - 1]
                    into += v[r, c0]
                if active[r, c1] and active[r, c1 + 1]:
                    wr += v[r, c1 + 1]
                    into += v[r, c1]
            diag = leak + into
            c[INV, by, bx] = 1.0 / diag if diag > 0.0 else 0.0
            c[LEAK, by, bx] = leak
            c[WU, by, bx] = wu
            c[WD, by, bx] = wd
            c[WL, by, bx] = wl
            c[WR, by, bx] = wr
            c[G, by, bx] = g1[by, bx]
            y[by, bx] = 1.0 if diag > 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def _restrict(u: np.ndarray, c: np.ndarray, cc: np.ndarray, y: np.ndarray) -> None:
    """Coefficients ``cc`` of the next coarser level from level coefficients ``c`` weighted by its iterate ``u``."""
    my, mx = _blocks(u)
    for by in range(1, my + 1):
        r0 = 2 * by - 1
        r1 = r0 + 1
        for bx in range(1, mx + 1):
            c0 = 2 * bx - 1
            c1 = c0 + 1
            leak = 0.0
            g = 0.0
            for r in (r0, r1):
                for col in (c0, c1):
                    leak += c[LEAK, r, col] * u[r, col]
                    g += c[G, r, col]
            # A coupling w of cell i to its neighbour k contributes w * u_k to the coarse coupling of i's block and,
            # when i and k lie in different blocks, w * u_k to the diagonal of k's block.
            wu = c[WU, r0, c0] * u[r0 - 1, c0] + c[WU, r0, c1] * u[r0 - 1, c1]
            wd = c[WD, r1, c0] * u[r1 + 1, c0] + c[WD, r1, c1] * u[r1 + 1, c1]
            wl = c[WL, r0, c0] * u[r0, c0 - 1] + c[WL, r1, c0] * u[r1, c0 - 1]
            wr = c[WR, r0, c1] * u[r0, c1 + 1] + c[WR, r1, c1] * u[r1, c1 + 1]
            into = (
                c[WD, r0 - 1, c0] * u[r0, c0]
                + c[WD, r0 - 1, c1] * u[r0, c1]
                + c[WU, r1 + 1, c0] * u[r1, c0]
                + c[WU, r1 + 1, c1] * u[r1, c1]
                + c[WR, r0, c0 - 1] * u[r0, c0]
                + c[WR, r1, c0 - 1] * u[r1, c0]
                + c[WL, r0, c1 + 1] * u[r0, c1]
                + c[WL, r1, c1 + 1] * u[r1, c1]
            )
            diag = leak + into
            cc[INV, by, bx] = 1.0 / diag if diag > 0.0 else 0.0
            cc[LEAK, by, bx] = leak
            cc[WU, by, bx] = wu
            cc[WD, by, bx] = wd
            cc[WL, by, bx] = wl
            cc[WR, by, bx] = wr
            cc[G, by, bx] = g
            y[by, bx] = 1.0 if diag > 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def _over_correct(y: float, power: float) -> float:
    """``y ** power`` for ``y`` in ``[1/2, 2]``; beyond, ``y`` times the over-correction reached at the range's ends.

    Over-correcting a factor that is far from 1 (the first cycles of a cold start) would overshoot by decades and can
    push a block below the 1e-300 floor, where a multiplicative correction can never lift it again. Within 1 % of 1
    (nearly every block after the first few cycles) a second-order expansion replaces ``pow``, which made the
    correction pass 3x dearer; its error, below 1e-7 of the factor's distance from 1, only shifts the transient.
    A linear over-correction instead was measured to need 53 cycles instead of 21 on a warm start after a goal move.
    """
    t = y - 1.0
    if abs(t) <= 0.01:
        return 1.0 + power * t * (1.0 + 0.5 * (power - 1.0) * t)
    if y > 2.0:
        return y * float(2.0 ** (power - 1.0))
    if y < 0.5:
        return y * float(0.5 ** (power - 1.0))
    return float(y**power)


@numba.njit(cache=True, nogil=True)
def _correct_fine(v: np.ndarray, active: np.ndarray, y: np.ndarray, power: float) -> float:
    """``v *= _over_correct(y_B)`` on active fine cells, clipped to 1, unless the cell stays below
    ``CORRECTED_FLOOR``; returns the largest ``|factor - 1|`` of the factors applied."""
    my, mx = _blocks(v)
    worst = 0.0
    for by in range(1, my + 1):
        for bx in range(1, mx + 1):
            yb = y[by, bx]
            # y = 0 marks a block with no active cell (or one whose factor underflowed: the smoother revives it).
            if yb == 1.0 or yb == 0.0:
                continue
            if not (yb > 0.0):  # NaN (or a negative factor, which positive sums cannot produce)
                worst = np.inf
                continue
            f = _over_correct(yb, power)
            applied = False
            for r in (2 * by - 1, 2 * by):
                for col in (2 * bx - 1, 2 * bx):
                    # Near the floor the smoother alone decides: there the smoother flushes cells to 0 that the
                    # linear equations keep positive, the coarse factors disagree with it, and cells would flip
                    # between two values forever. A correction that starts or ends above the guard is applied.
                    x = v[r, col]
                    if active[r, col] and max(x, x * f) >= CORRECTED_FLOOR:
                        v[r, col] = min(x * f, 1.0)
                        applied = True
            change = abs(f - 1.0)
            if applied and not (change <= worst):
                worst = change if f == f else np.inf
    return worst


@numba.njit(cache=True, nogil=True)
def _correct(u: np.ndarray, c: np.ndarray, y: np.ndarray) -> None:
    """``u *= _over_correct(y_B, COARSE_POWER)`` on the active cells of a coarse level."""
    my, mx = _blocks(u)
    for by in range(1, my + 1):
        for bx in range(1, mx + 1):
            yb = y[by, bx]
            if yb == 1.0:
                continue
            f = _over_correct(yb, COARSE_POWER)
            for r in (2 * by - 1, 2 * by):
                for col in (2 * bx - 1, 2 * bx):
                    if c[INV, r, col] > 0.0:
                        u[r, col] *= f


@numba.njit(cache=True, nogil=True)
def _accelerate(y: np.ndarray, y1: np.ndarray, c: np.ndarray) -> None:
    """Replace a level's second cycle iterate ``y`` by ``1 + a (y1 - 1) + b (y - y1)``, a K-cycle step.

    ``y1`` is the iterate after the first of the level's two cycles (both started from 1). ``a, b`` minimise the
    2-norm of the residual ``g + W y - D y`` weighted by ``1 / D`` (per-row relative, so the far field counts as
    much as the goal's neighbourhood), then are clipped to ``[1, 2]``: the unclipped fit serves the many rows near
    a change and can all but stop the few slow far-field rows (a warm 1024**2 office solve stalled at 0.055 decades
    after 420 cycles), while ``a, b >= 1`` reduces every slowly converging component at least as much as the plain
    pair of cycles does. Each cell stays within a factor 2 of ``y``, so positivity never depends on the fit; an
    ill-conditioned or non-finite fit keeps ``y``.
    """
    ny = y.shape[0] - 2
    nx = y.shape[1] - 2
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    b1 = 0.0
    b2 = 0.0
    for iy in range(1, ny + 1):
        for ix in range(1, nx + 1):
            inv = c[INV, iy, ix]
            if inv > 0.0:
                wu = c[WU, iy, ix]
                wd = c[WD, iy, ix]
                wl = c[WL, iy, ix]
                wr = c[WR, iy, ix]
                r0 = (c[G, iy, ix] + wu + wd + wl + wr) * inv - 1.0
                s1 = wu * y1[iy - 1, ix] + wd * y1[iy + 1, ix] + wl * y1[iy, ix - 1] + wr * y1[iy, ix + 1]
                s2 = wu * y[iy - 1, ix] + wd * y[iy + 1, ix] + wl * y[iy, ix - 1] + wr * y[iy, ix + 1]
                # A d for d1 = y1 - 1 and d2 = y - y1 (inactive neighbours hold 0 and have zero couplings)
                q1 = (s1 - (wu + wd + wl + wr)) * inv - (y1[iy, ix] - 1.0)
                q2 = (s2 - s1) * inv - (y[iy, ix] - y1[iy, ix])
                a11 += q1 * q1
                a12 += q1 * q2
                a22 += q2 * q2
                b1 -= r0 * q1
                b2 -= r0 * q2
    det = a11 * a22 - a12 * a12
    if not (det > 1e-12 * a11 * a22):
        return
    a = (b1 * a22 - b2 * a12) / det
    b = (a11 * b2 - a12 * b1) / det
    if not (np.isfinite(a) and np.isfinite(b)):
        return
    a = min(max(a, 1.0), 2.0)
    b = min(max(b, 1.0), 2.0)
    for iy in range(1, ny + 1):
        for ix in range(1, nx + 1):
            if c[INV, iy, ix] > 0.0:
                last = y[iy, ix]
                new = 1.0 + a * (y1[iy, ix] - 1.0) + b * (last - y1[iy, ix])
                y[iy, ix] = min(max(new, 0.5 * last), 2.0 * last)


@numba.njit(cache=True, nogil=True)
def _coarse_solve(us: List, cs: List, saved: List) -> None:
    """``GAMMA`` accelerated W-cycles on level 1's problem (level ``l`` is ``us[l - 1]``, ``cs[l - 1]``).

    Each level ``l`` above the coarsest smooths once, restricts to ``l + 1``, runs ``GAMMA`` cycles there (their
    first iterate kept in ``saved``, then combined by :func:`_accelerate`), corrects and smooths once; the coarsest is
    smoothed to ``COARSEST_TOL``. Level 1's own cycles are accelerated the same way. Written as a loop over the
    cycles still owed per level, because numba's cache does not reload recursive functions safely.
    """
    deepest = len(us)
    owed = np.zeros(deepest + 1, dtype=np.int64)
    owed[0] = GAMMA - 1
    level = 1
    entering = True
    while True:
        if entering:
            if level < deepest:
                _smooth(us[level - 1], cs[level - 1], 1)
                _restrict(us[level - 1], cs[level - 1], cs[level], us[level])
                owed[level] = GAMMA - 1
                level += 1
                continue
            for _ in range(COARSEST_SWEEPS):
                if _smooth(us[level - 1], cs[level - 1], 1) <= COARSEST_TOL:
                    break
        # ``level`` has finished a cycle: run its parent's next owed cycle, or accelerate and finish the parent.
        parent = level - 1
        if owed[parent] > 0:
            if owed[parent] == GAMMA - 1:
                saved[level - 1][:] = us[level - 1]
            owed[parent] -= 1
            entering = True
            continue
        _accelerate(us[level - 1], saved[level - 1], cs[level - 1])
        if parent == 0:
            return
        _correct(us[parent - 1], cs[parent - 1], us[parent])
        _smooth(us[parent - 1], cs[parent - 1], 1)
        level = parent
        entering = False


@numba.njit(cache=True, nogil=True)
def _level_one_rhs(v: np.ndarray, active: np.ndarray, g1: np.ndarray) -> None:
    """Level-1 right side ``g1``: per 2x2 block, the Dirichlet values (``v`` of inactive 4-neighbours: 1 on goals,
    0 on walls) summed over the block's active cells."""
    my, mx = _blocks(v)
    for iy in range(1, 2 * my + 1):
        for ix in range(1, 2 * mx + 1):
            if active[iy, ix]:
                g = 0.0
                if not active[iy - 1, ix]:
                    g += v[iy - 1, ix]
                if not active[iy + 1, ix]:
                    g += v[iy + 1, ix]
                if not active[iy, ix - 1]:
                    g += v[iy, ix - 1]
                if not active[iy, ix + 1]:
                    g += v[iy, ix + 1]
                g1[(iy + 1) // 2, (ix + 1) // 2] += g


@numba.njit(cache=True, nogil=True)
def hierarchy(v: np.ndarray, active: np.ndarray) -> tuple[List, List, List, np.ndarray]:
    """Coarse levels (typed lists, level 1 first, down to at most 2x2): iterates, coefficients, first-cycle iterates
    (for :func:`_accelerate`), and the constant level-1 right side ``g1``."""
    ny, nx = v.shape[0] - 2, v.shape[1] - 2
    us = List()
    cs = List()
    my, mx = ny, nx
    while True:
        my, mx = (my + 1) // 2, (mx + 1) // 2
        shape = padded_shape(my, mx)
        us.append(np.zeros(shape))
        cs.append(np.zeros((7, shape[0], shape[1])))
        if max(my, mx) <= 2:
            break
    g1 = np.zeros(us[0].shape)
    _level_one_rhs(v, active, g1)
    saved = List()
    for u in us:
        saved.append(np.zeros_like(u))
    return us, cs, saved, g1


@numba.njit(cache=True, nogil=True)
def cycle(
    v: np.ndarray,
    active: np.ndarray,
    us: List,
    cs: List,
    saved: List,
    g1: np.ndarray,
    presmooth: bool,
    rows: np.ndarray,
    cols: np.ndarray,
    start: np.ndarray,
) -> float:
    """One fine W(1,1) cycle on ``v``, led by the local sweeps over the cells ``rows, cols`` (see
    :func:`hot_cells`; ``start``: scratch of the same length) unless ``presmooth`` is false; returns a bound on its
    largest relative change of a cell.

    The bound is the sum of the local sweeps' change, the pre-smoothing change, the largest correction factor's
    distance from 1 and the post-smoothing change, each a per-cell maximum (NaN makes it inf).
    """
    local = _local_smooth(v, rows, cols, LOCAL_SWEEPS, start) if presmooth else 0.0
    pre = _fine_smooth(v, active, 1) if presmooth else 0.0
    _restrict_fine(v, active, g1, cs[0], us[0])
    _coarse_solve(us, cs, saved)
    correction = _correct_fine(v, active, us[0], FINE_POWER)
    return local + pre + correction + _fine_smooth(v, active, 1)


@numba.njit(cache=True, nogil=True)
def _iterate(
    v: np.ndarray,
    active: np.ndarray,
    levels: tuple[List, List, List, np.ndarray],
    tol: float,
    max_cycles: int,
    cold: bool,
    rows: np.ndarray,
    cols: np.ndarray,
) -> tuple[int, int, bool, float]:
    """Cycles on ``v`` with the coarse ``levels`` of :func:`hierarchy` until one changes no cell by more than ``tol``
    (at most ``max_cycles``); returns ``(cycles, full fine sweeps, converged, the last cycle's change bound)``."""
    us, cs, saved, g1 = levels
    start = np.empty(rows.size)
    worst = np.inf
    sweeps = 0
    for k in range(max_cycles):
        presmooth = k > 0 or not cold
        worst = cycle(v, active, us, cs, saved, g1, presmooth, rows, cols, start)
        sweeps += 1 + presmooth
        if worst <= tol:
            return k + 1, sweeps, True, worst
    return max_cycles, sweeps, False, worst


@numba.njit(cache=True, nogil=True)
def moved_box(
    v: np.ndarray, before: np.ndarray, active: np.ndarray, moved: float, margin: int
) -> tuple[int, int, int, int]:
    """The box ``(r0, r1, c0, c1)`` (padded rows ``r0..r1`` and columns ``c0..c1``, inclusive) that holds every active
    cell whose ``v`` differs from ``before`` by more than ``moved`` relative (NaN counts as moved), grown by ``margin``
    cells, clipped to the even interior and made even-sized (whole 2x2 blocks); ``r1 < r0`` if no cell moved."""
    h, w = v.shape
    r0, r1, c0, c1 = h, -1, w, -1
    for iy in range(1, h - 1):
        for ix in range(1, w - 1):
            if active[iy, ix] and not (abs(v[iy, ix] - before[iy, ix]) <= moved * v[iy, ix]):
                r0 = min(r0, iy)
                r1 = max(r1, iy)
                c0 = min(c0, ix)
                c1 = max(c1, ix)
    if r1 < 0:
        return 1, 0, 1, 0
    r0, r1 = _even_span(r0 - margin, r1 + margin, h - 2)
    c0, c1 = _even_span(c0 - margin, c1 + margin, w - 2)
    return r0, r1, c0, c1


@numba.njit(cache=True, nogil=True)
def _even_span(lo: int, hi: int, top: int) -> tuple[int, int]:
    """``[lo, hi]`` clipped to ``[1, top]`` (``top`` even) and grown by one where needed to an even length."""
    lo = max(lo, 1)
    hi = min(hi, top)
    if (hi - lo + 1) & 1:
        if hi < top:
            hi += 1
        else:
            lo -= 1
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _box_solve(
    v: np.ndarray,
    active: np.ndarray,
    box: tuple[int, int, int, int],
    tol: float,
    max_cycles: int,
    rows: np.ndarray,
    cols: np.ndarray,
) -> tuple[int, int]:
    """Warm cycles on the active cells of ``box`` alone (see :func:`moved_box`), the ring of cells around it held at
    their values as Dirichlet data, until the box passes the stopping test; writes the box back into ``v``.

    The box is a padded grid of its own (its even interior, the ring as border), so the cycles cost what its cells
    cost. ``rows, cols``: the local cells of the whole grid; those inside the box are kept. Returns ``(cycles, the
    box's active cells)``.
    """
    r0, r1, c0, c1 = box
    sub = v[r0 - 1 : r1 + 2, c0 - 1 : c1 + 2].copy()
    mask = active[r0 - 1 : r1 + 2, c0 - 1 : c1 + 2].copy()
    mask[0, :] = 0
    mask[-1, :] = 0
    mask[:, 0] = 0
    mask[:, -1] = 0
    inside = (rows >= r0) & (rows <= r1) & (cols >= c0) & (cols <= c1)
    cycles, _, _, _ = _iterate(
        sub, mask, hierarchy(sub, mask), tol, max_cycles, False, rows[inside] - (r0 - 1), cols[inside] - (c0 - 1)
    )
    v[r0 : r1 + 1, c0 : c1 + 1] = sub[1:-1, 1:-1]
    cells = 0
    for iy in range(mask.shape[0]):
        for ix in range(mask.shape[1]):
            cells += mask[iy, ix]
    return cycles, cells


@numba.njit(cache=True, nogil=True)
def solve(
    v: np.ndarray, active: np.ndarray, tol: float, max_cycles: int, cold: bool, rows: np.ndarray, cols: np.ndarray
) -> tuple[int, int, bool, float, int, int]:
    """W(1,1) cycles on the padded ``v`` (storage ``padded_shape``) until a cycle changes no cell by more than ``tol``.

    ``v`` holds the Dirichlet values on inactive cells (1 on goals, 0 on walls and cut-off cells) and a positive seed
    on every ``active`` cell. ``cold``: the seed carries no information, so the first cycle skips its pre-smoothing
    and local sweeps. ``rows, cols``: the cells of the local sweeps (:func:`hot_cells`; empty for none). A warm start
    runs one full cycle, then cycles on the box of the cells that cycle moved if the box is small enough
    (:func:`moved_box`, ``BOX_SHARE``), then full cycles until the test passes on every cell; ``max_cycles`` bounds
    all of them together.
    Returns ``(full cycles, full fine sweeps, converged, the last cycle's change bound, the box's active cells, box
    cycles)``; the box figures are 0 when no box ran.
    """
    levels = hierarchy(v, active)
    if cold or max_cycles == 0:
        cycles, sweeps, converged, worst = _iterate(v, active, levels, tol, max_cycles, cold, rows, cols)
        return cycles, sweeps, converged, worst, 0, 0
    before = v.copy()
    cycles, sweeps, converged, worst = _iterate(v, active, levels, tol, 1, False, rows, cols)
    if converged:
        return cycles, sweeps, converged, worst, 0, 0
    box = moved_box(v, before, active, tol, BOX_MARGIN)
    r0, r1, c0, c1 = box
    box_cycles = box_cells = 0
    if r1 >= r0 and (r1 - r0 + 1) * (c1 - c0 + 1) <= BOX_SHARE * (v.shape[0] - 2) * (v.shape[1] - 2):
        box_cycles, box_cells = _box_solve(v, active, box, tol, max_cycles - cycles, rows, cols)
    more, more_sweeps, converged, worst = _iterate(
        v, active, levels, tol, max_cycles - cycles - box_cycles, False, rows, cols
    )
    return cycles + more, sweeps + more_sweeps, converged, worst, box_cells, box_cycles
