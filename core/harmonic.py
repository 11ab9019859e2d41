"""Harmonic potentials on occupancy grids, solved for v = 1 - phi to full relative precision.

Problem
-------
On the FREE cells of an int8 label map (``core.grid``: FREE, OBSTACLE, GOAL; arrays indexed ``[iy, ix]``) solve the
5-point Laplace equation with Dirichlet values at every non-free cell: ``phi = 1`` on obstacles and ``phi = 0`` on
goals, the paper's convention. Cells outside the grid count as obstacles, so the map border is a wall.

Why v, and why relative accuracy
--------------------------------
* ``phi`` sits just below 1 far from the goal; on an office map of 32-cell rooms ``1 - phi`` falls by ~2.5 decades
  per room, far below float64 resolution at 1.0. So the unknown is ``v = 1 - phi`` (goal 1, obstacle 0), whose
  floating point is relative near 0. ``phi`` is derived from ``v`` and may round to exactly 1.0; ``v`` is the field
  to descend on.
* Because ``v`` spans hundreds of decades (158 on the 1024**2 office map), accuracy and convergence are measured
  *relatively*, cell by cell: an iteration stops when no cell changed by more than ``tol`` times its own value. A
  cell revived from 0 counts as a change of at least 1, so the test cannot pass before every goal-connected cell is
  positive. Off-the-shelf solvers test an absolute residual instead: pyamg on the ``v`` form returns zero or
  negative ``v`` on most of a 1024**2 office map.
* Free cells in a component that contains no goal get ``v = 0`` (``phi = 1``) exactly and are not iterated (a
  flood fill from the goals finds them), so they can neither stall the stopping test nor count as a failure.
* Values below ``1e-300`` are flushed to 0: subnormal arithmetic is ~10x slower. That is the documented floor. The
  last cells above it see their flushed neighbours as 0 and so lose relative accuracy (0.03 decades at worst on a
  one-cell corridor, whose v falls 0.57 decades per cell); from 1e-290 up the field is as accurate as anywhere.
  The multigrid leaves cells that stay below 1e-280 to its smoother: near the floor the smoother's flushes make
  coarse factors disagree with it, and a corrected cell flipped between two values forever.

Method "multigrid" (the default): multiplicative aggregation multigrid
-----------------------------------------------------------------------
The aggregation/disaggregation method for Markov chains, on the 2x2 blocks of the grid (``core.harmonic_mg``).
Figures below: 2-core machine shared with other jobs, office ("rooms") maps of ``app.benchmarks.harmonic``.

* *Coarse operators from positive terms only.* With the current iterate ``x`` as weights, ``v_k = x_k y_B`` for the
  cells ``k`` of block ``B``; summing the block's equations gives a coarse equation for ``y`` whose diagonal is the
  block's leak to walls and goals plus its couplings out of the block, all ``x``-weighted sums of positive terms.
  Nothing is subtracted, so the coarse equations keep full relative precision however many decades ``x`` spans
  (the usual residual-correction multigrid subtracts ``A x`` from ``b`` and loses everything below ``1e-16 * b``).
  Levels halve down to at most 2x2 cells; the coarsest is smoothed to a relative change of 1e-12.
* *Multiplicative correction.* Each fine cell is multiplied by its block's coarse factor ``y`` (near 1 once
  converged), so a correction is relative, never pushes a positive value to 0 or below, and a fixed point of the
  cycle is a fixed point of its Gauss-Seidel smoother, i.e. the exact solution.
* *Smoother: red-black Gauss-Seidel* (omega = 1), one sweep before and one after the coarse correction; red and
  black half-sweeps are fused into one pass over memory (row ``iy``'s red cells, then row ``iy - 1``'s black ones).
  Gauss-Seidel has a nonnegative error propagator, so rounding noise is damped like the solution itself and needs
  no special guard. Over-relaxed smoothing paid nothing: omega 1.15 / 1.3 / 1.5 needed 18 / 22 / 31 cycles on
  the 256**2 office map and 20 / 26 / 38 on the open one, against 20 and 18 for Gauss-Seidel.
* *W-cycles with a K-cycle step.* Every coarse level runs two cycles of the next one; their two iterates are then
  combined as ``1 + a (y1 - 1) + b (y2 - y1)``, ``a, b`` fitted to the level's relative residual and clipped to
  ``[1, 2]`` (see ``harmonic_mg._accelerate`` for why the clip). On the 1024**2 office map this cut the cycles
  from 40 to 24 (256**2: 22 to 20). The same step across pairs of fine cycles saved 1-2 cycles and was dropped;
  Anderson acceleration of the outer iteration (depth 1-5) saved at most 4 of 21 cycles on a warm start.
* *Over-correction.* A block-constant correction under-corrects smooth errors; raising the fine-level factor to a
  power (``y ** 1.6``) cuts the cycles. Before the local sweeps (below) 1.8 was best: on the 256**2 office map it
  cut the cycles from 46 to 22 (power 2 needed 29 there, 1.8 at every level diverges). With the local sweeps 1.6
  is best: cold / warm after a goal move / warm after an added obstacle took 15 / 12 / 11 cycles on the 256**2
  office map and 16 / 11 / 13 on the open one, against 17 / 13 / 12 and 18 / 12 / 13 at 1.8, 16 / 12 / 11 and
  16 / 11 / 13 at 1.7, 16 / 12 / 11 and 16 / 12 / 14 at 1.5, 21 / 16 / 15 and 23 / 14 / 17 at 2 (1024**2 office:
  22 / 18 / 12 at 1.6 against 24 / 19 / 12 at 1.8). Factors beyond ``[1/2, 2]`` are not raised further (a cold
  start's first factors are 1e5 and more; over-correcting them pushed a one-cell corridor below the 1e-300 floor,
  where a multiplicative correction cannot lift it again), and within 1 % of 1 a second-order expansion replaces
  ``pow`` (the correction pass went from 4.8 to 1.4 ms at 1024**2). A linear over-correction ``1 + 1.8 (y - 1)``
  was as cheap but needed 53 cycles instead of 21 on a warm start after a 3-cell goal move. (Figures in this bullet
  were measured before the coarse levels were over-corrected too; see the next bullet.)
* *Coarse over-correction.* The coarse levels' corrections are raised to the power 1.5 as well
  (``harmonic_mg.COARSE_POWER``; the fine level keeps 1.6). The same under-correction happens at every level, and
  it compounds over the levels. On the 1024**2 office map after a one-cell goal move, the exactly solved level-1
  problem gives +0.029 decades where +0.047 are needed, the same near the goal and in the far corner. One W-cycle of
  unraised coarse corrections gave +0.023 beside the goal and +0.0000 in the far corner, so the far field waited
  for 5 cycles (below). Powers 1.0 / 1.2 / 1.3 / 1.4 / 1.5 / 1.6 on the coarse levels, cycles cold / warm after the
  goal move / warm after the added obstacle (full cycles, no box): 1024**2 office 22 / 18 / 12, 20 / 15 / 10,
  19 / 14 / 10, 19 / 13 / 9, 18 / 12 / 9, 18 / 12 / 9; 256**2 office 15 / 12 / 11, 15 / 11 / 10, 15 / 11 / 10,
  14 / 11 / 10, 14 / 10 / 10, 14 / 10 / 10; open 256**2 16 / 11 / 13, 15 / 11 / 12, 14 / 10 / 12, 13 / 10 / 12,
  13 / 10 / 11, 13 / 10 / 11. 1.5 is as good as 1.6 and further from the divergence of 1.8 at every level. The
  snake corridor and the 600-cell line of the tests take 104 and 130 cycles, as before.
* *Local sweeps.* Every cycle but a cold first one begins with 8 Gauss-Seidel sweeps over the active cells within
  8 cells (Chebyshev) of a goal or of a cell whose label changed since the seed (found from the seed alone, see
  ``_mark_sources``), unless those are more than 1/16 of the active cells; then only those near a changed cell,
  or, if those are too many as well, none. Measured on the 256**2 office map after a one-cell goal move, once the
  first cycles have removed the large errors the slowest error sits beside the goal: the far field follows the
  goal room's values, so it decays only as fast as they converge. Local sweeps there (radius 16, 16 sweeps, power
  1.8) cut the cycles from 25 to 17 cold and from 21 to 12 warm (open map 27 to 18 and 24 to 11; after an added
  obstacle 20 to 17 and 14 to 11); radius 8 with 8 sweeps did as well (17 and 13 on the first pair) for under 1 %
  of a cycle's work (256 cells x 8 sweeps, against 2 x 65 536 for the fine sweeps and as much again on the coarse
  levels). Radius 4 or 2, or 4 sweeps, left 1-8 more cycles on some maps. Sweeps near every
  door's corners (re-entrant corners, the textbook place for local relaxation) saved nothing more, nor did more
  coarse work (three level-1 solves per cycle: 26 cycles instead of 25), nor a second fine sweep before or after
  the correction (at most 1 cycle): what remains is the two-grid rate of block-constant aggregation.
* *Start.* A cold start is ``v = 1`` on every goal-connected cell (the maximum principle's upper bound): positive,
  which the multiplicative correction needs; the first cycle skips its pre-smoothing and local sweeps, so its
  coarse levels act before any fine work is done. A full-multigrid start (coarse solves with geometric weights
  first, then up the levels) was measured and saved nothing: geometric coarse problems leak through walls and left
  ~50 decades of error on the 1024**2 office map, no better than one plain cycle. Bilinear instead of
  block-constant correction was slower (26-33 cycles instead of 22, at 3x the cost per correction).
* *Stopping test.* A cycle's relative change is bounded by the sum of its local sweeps' change (exact, per cell,
  over all of them), its pre-smoothing change, its largest correction ``|factor - 1|`` and its post-smoothing
  change, each a per-cell maximum computed inside the kernels (no copy of the iterate, no separate convergence
  pass). The solve stops once that bound is ``<= tol``. The cycle contracts the error by ~0.2-0.4 per cycle, and
  the bound runs ~10x above the true error: at ``tol = 1e-8`` the error against a direct solve is below 2e-9
  decades on every benchmark and test map (14 cycles at 256**2, 18 at 1024**2; ~100 on the one-cell snake corridor
  of the tests, where every 2x2 block straddles a wall).
* *Threads.* Kernels are serial ``njit(nogil=True)``. A ``prange``-over-rows red-black sweep took 1.55 ms at best
  against 2.7 ms serial at 1024**2, but 17 ms at the median on the shared 2-core machine, and cannot be fused.

Method "sor": red-black SOR (``core.harmonic_sor``), the user's original design, kept selectable
-------------------------------------------------------------------------------------------------
* ``omega`` comes from the Jacobi spectral radius of the *masked* operator, ``omega = 2 / (1 + sqrt(1 - rho_J**2))``,
  ``rho_J`` from a short Lanczos run that costs a few dozen sweeps. Obstacles make it markedly smaller than for an
  empty box, and the textbook omega of the box never met the relative test on the 256**2 office map.
* ``omega`` is estimated for the labels being solved, also on a warm start. Reusing the previous field's ``omega``
  was the cause of a reported 2600-sweep warm office solve (5x a cold one): when the previous objective had many
  more goal cells (a smaller ``rho_J``), its ``omega`` is far below the optimum for the new labels, and SOR is very
  sensitive to an ``omega`` below the optimum (measured on the 256**2 office map: 2174 sweeps warm with the stale
  ``omega`` 1.64, against 534 cold with the estimated 1.83).
* Over-relaxation has two known failure modes on ``v``, and both are removed:

  - *Overshoot below zero.* A cell may never lose more than half its value in one update (projection onto
    ``[v_old / 2, 1]``). Positive values stay positive, the bound is inactive at the solution, and fixed points of
    the projected iteration are exactly the solution, so it only affects the transient.
  - *A rounding-noise floor.* SOR's error propagator has negative entries, so it carries ulp-sized flips of
    converged cells from large-v regions into regions with v 100 decades smaller; measured on the 1024**2 office
    map this left ~10 decades of error at omega = 1.8. Updates smaller than a few ulps are therefore not written:
    converged regions become exactly stationary and the far field converges to ~1e-13 relative error.

* It needs 534-1956 sweeps where the multigrid needs 16-25 cycles, because the relative error injected near the
  goal crosses the map as a signed SOR transient before it decays; warm starts barely shorten that transient.

Guarantees of a converged field (``converged=True``), both methods: ``0 <= v <= 1``; ``v > 0`` on every
goal-connected free cell whose exact value is above ~1e-300; ``v`` agrees with a direct solve to a relative error
of about ``tol`` per cell (multigrid) or ``tol / (2 - omega)`` (SOR); hence every goal-connected free cell has a
4-neighbour with strictly larger ``v`` wherever the exact field's neighbour gap exceeds that error (always, near
walls, where it is at least a third of the cell's value). NaN never passes a stopping test.

Warm starts
-----------
``init`` (a previous :class:`HarmonicField`, or its ``v`` array) only seeds the iteration. Its values are used on the
cells that are free and goal-connected *now*, clipped to ``[0, 1]``; cells that are now obstacles, goals or cut off
from every goal are reset to their exact values (0, 1, 0). For the multigrid, seeded cells below 1e-300 (former
obstacles, newly connected regions) take the value of a nearest seeded cell or goal (``_fill_unseeded``), since a
multiplicative correction cannot lift a 0; on the planner's office trace (a warm solve there finds ~10 % of its
cells changed, and cells up to 300 decades off) this took the warm solves from 14.5 to 13.9 cycles on average,
against 1 on those cells, a cold start's value. The
stopping test is the same relative per-cell test as for a cold start, so a stale or even wildly wrong seed (zeros,
values above 1, negative, huge or subnormal: a property test draws any finite array) can only cost iterations,
never change the answer beyond ``tol``; a seed that disagrees with the labels nearly everywhere gets no local
sweeps (too many changed cells), which costs a few cycles at most. A seed with NaN or inf on a free cell is rejected:
it would mean the caller's state is corrupt, and silently discarding it would hide that.

*Box cycles.* A warm start runs one full cycle and then finds the box of the active cells that this cycle moved by
more than ``tol`` (grown by ``harmonic_mg.BOX_MARGIN`` = 16 cells, in whole 2x2 blocks). If the box holds at most
half the grid, cycles run on the box alone until it passes the stopping test. The box is a padded grid of its own,
and the ring of cells around it holds the iterate's values as Dirichlet data. Full cycles then run until the test
passes on every cell, so the box can save work but never decides the answer. A change leaves most cells of a large
map alone. An obstacle added at cells ``c`` lowers ``v`` by ``u(x) = sum_c v(c) H(x, c)``, where ``H(x, c)`` is the
probability that a walk from ``x`` enters ``c`` before a goal or another wall: a quarter of the expected visits
``G(x, n)`` to ``c``'s free neighbours ``n``. The Green's function is symmetric, so ``G(x, n) = H(n, x) G(x, x)``,
and ``H(n, x) v(x) <= v(n)`` (a walk from ``n`` that visits ``x`` still has to reach a goal). Together, ``u(x) /
v(x) <= sum_c sum_n v(c) v(n) G(x, x) / (4 v(x)**2)``: the ratio enters squared, and ``G(x, x)`` grows only
logarithmically with the map, so cells many decades above the changed ones do not move. Measured on the 1024**2
office map with a 3x3 obstacle at its centre: 2 full cycles plus 8 box cycles on 34 % of the cells, 0.33x the CPU
time of an 18-cycle cold solve, 8.9e-11 decades off a direct solve. Before the box it took 12 full cycles, 0.55x a
22-cycle cold solve, and before the coarse over-correction it took 2 + 11 cycles, 0.27-0.3x. The cells that this
obstacle moves by more than ``tol`` fill a box of 87 % of the 256**2 map, where the box is not used. A goal move
moves every cell, so it never uses the box; there the box costs one copy of the iterate and one pass to find it.

*The floor after a goal move.* After a one-cell goal move on the 256**2 office map, ``log10 (v_new / v_old)`` is
0.039 decades in the first column of rooms and 0.055 in the first row, and it varies smoothly between. The goal's
corner room has two doors, and the move shifts the balance between them. The seed's error is therefore a
near-constant factor over the far field, plus a smooth remainder of +-0.008 decades, plus 0.15 decades at the former
goal cells. What a cycle does with each part, measured on the same map:

* *A pure constant factor.* One cycle removes it (5e-2 to 3e-14 decades) if the level-1 problem is solved exactly
  (30 W-cycles), with no pre-smoothing and no over-correction: the seed is then exactly the shape that the
  aggregation assumes.
* *A smooth factor that is not constant* (a half sine or a ramp across the map, 0.05 decades). It falls only 0.3-0.4x
  per cycle, even with the exact level-1 solve. Block-constant aggregation makes the coarse operator about twice too
  stiff for a smooth correction (a block-constant correction carries the energy of its jumps), and the
  over-correction power and the K-cycle step repay only part of that. Bilinear interpolation of the coarse factors
  over the same coarse operators was slower: 17-25 cycles cold and 13-23 warm, against 16 and 12.
* *The near-constant far field on 1024**2* is not removed in one cycle either. Before the coarse over-correction,
  the far-field error stayed at 0.051, 0.048, 0.047, 0.045 and 0.037 decades for 5 cycles, while a front of
  corrected cells crossed the map from the goal (~150 cells a cycle). The exact level-1 solution carries the
  goal's factor to the far field unchanged: the seed is harmonic there, so the far blocks' coarse equations
  balance exactly and they follow their neighbours towards the goal. The W-cycle brought it there only as far as
  the compounded under-correction let it. Two coarse solves per cycle removed the stall (12 cycles instead of 18),
  but they cost as much as the cycles they saved. Front-loading them (2 or 3 in the first cycles only) saved 2-3
  cycles for the same time, and more cycles on the deep levels (gamma 3 or 4 from level 3, 4, 5 or 6) saved 0-2
  cycles. With the coarse over-correction the error is 0.15, 0.046, 0.022 and 0.0018 decades after 0-3 cycles,
  and 12 cycles reach ``tol``.

From the seed's 0.15 decades down to ``tol``, a warm and a cold solve contract alike, by 0.15-0.4 per cycle. A warm
solve therefore saves at most about the cycles that a cold one needs to reach 0.15 decades: 4 of 14 on 256**2 and 9
of 18 on 1024**2 (``cold_cycles_to_seed_error`` in ``viewpoint bench harmonic``). That puts the floor at 10 and 9
cycles, 0.71x and 0.5x a cold solve. The measured warm solves take 10 and 12 cycles, 0.78x a cold solve's CPU time
on both maps (0.66x and 0.62x in wall time, one run at load average 16). Before the coarse over-correction they took
12 of 15 and 18 of 22 cycles, 0.83x and 0.86x. A warm solve at 0.3x a cold one would have to cover ~8 decades in 4-6
cycles, which needs a cycle that cuts a smooth relative error ~100x: a different coarse space (smoothed aggregation
built from positive sums only), not a better seed. Other first cycles were tried (before the coarse over-correction)
and saved nothing: no fine pre-sweep (12 cycles), four times the local sweeps (12), and a seed made exact over the
goal's room (same rate). The local sweeps around the changed cells are what a warm start gains beyond the seed
itself (21 to 12 cycles). A local solve around the change before the global cycles was measured earlier and saved
nothing beyond them. Re-solving unchanged labels from their own field takes 1-2 cycles.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from core import harmonic_mg, harmonic_sor
from core.errors import ViewpointError
from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE

Method = Literal["multigrid", "sor"]
METHODS: tuple[Method, ...] = ("multigrid", "sor")


class HarmonicInputError(ViewpointError, ValueError):
    """Bad labels, seed or option passed to :func:`solve` (a ValueError too, for callers that catch that)."""


@dataclass(frozen=True, slots=True)
class HarmonicField:
    """A solved harmonic potential on a ``(ny, nx)`` grid.

    ``phi``: float64 ``(ny, nx)``, paper convention, 1 at obstacles and 0 at goals; far from goals it rounds to 1.0.
    ``v``: float64 ``(ny, nx)``, ``1 - phi`` without cancellation: 1 at goals, 0 at obstacles and at free cells with
    no goal in their component, strictly positive elsewhere (down to ~1e-300). Descend on this one.
    ``method``: ``"multigrid"`` or ``"sor"``, the method that ran.
    ``cycles``: multigrid cycles performed (0 for SOR).
    ``sweeps``: fine-grid sweeps performed (each updates every free cell once): the SOR sweeps, or the multigrid's
    fine-level smoothing sweeps (two per cycle, one fewer on a cold start).
    ``converged``: the relative stopping test passed (never true if a value is NaN).
    ``omega``: the relaxation factor of the fine sweeps (1.0 for the multigrid's Gauss-Seidel smoother).
    ``max_update``: the largest relative change ``|dv| / v`` in the last sweep (SOR) or cycle (multigrid, a bound).
    ``seconds``: wall time of the solve, including the omega estimate. ``warm``: whether ``init`` seeded it.
    ``local_cells``: cells of the multigrid's local sweeps (near goals and changed cells; 0 for SOR), which are
    not counted in ``sweeps``.
    """

    phi: np.ndarray
    v: np.ndarray
    method: str
    cycles: int
    sweeps: int
    converged: bool
    omega: float
    max_update: float
    seconds: float
    warm: bool
    local_cells: int = 0
    box_cells: int = 0
    box_cycles: int = 0


@numba.njit(cache=True, nogil=True)
def _setup(labels: np.ndarray, v: np.ndarray, active: np.ndarray) -> int:
    """Write Dirichlet values into the padded ``v`` and mark goal-connected free cells in ``active``.

    ``labels`` is ``(ny, nx)``; ``v`` and ``active`` are at least ``(ny + 2, nx + 2)`` with a zero (obstacle)
    border, and ``v`` already holds the seed on free cells. Free cells with no goal in their 4-connected component
    are set to 0.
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
def _fill_unseeded(v: np.ndarray, active: np.ndarray) -> None:
    """Give every active cell of the padded ``v`` whose seed is below ``TINY`` the value of a nearest seeded cell or
    goal (breadth first from them, each cell taking the value of the neighbour that reached it first).

    The multiplicative correction needs a positive start; flat extension of the neighbouring field is positive, at
    most 1, and on a region that opened beside the field nearer its value than 1 (a cold start's value).
    """
    h, w = v.shape
    queue = np.empty(h * w, dtype=np.int64)
    tail = 0
    for iy in range(1, h - 1):
        for ix in range(1, w - 1):
            if active[iy, ix] and v[iy, ix] < harmonic_mg.TINY:
                v[iy, ix] = 0.0
    for iy in range(1, h - 1):
        for ix in range(1, w - 1):
            if v[iy, ix] > 0.0 and (active[iy, ix] or v[iy, ix] == 1.0):  # a seeded cell or a goal
                for jy, jx in ((iy - 1, ix), (iy + 1, ix), (iy, ix - 1), (iy, ix + 1)):
                    if active[jy, jx] and v[jy, jx] == 0.0:
                        queue[tail] = iy * w + ix
                        tail += 1
                        break
    head = 0
    while head < tail:
        c = queue[head]
        head += 1
        iy = c // w
        ix = c - iy * w
        for jy, jx in ((iy - 1, ix), (iy + 1, ix), (iy, ix - 1), (iy, ix + 1)):
            if active[jy, jx] and v[jy, jx] == 0.0:
                v[jy, jx] = v[iy, ix]
                queue[tail] = jy * w + jx
                tail += 1


# Source marks for the multigrid's local sweeps (harmonic_mg.hot_cells): near a goal, near a changed cell.
_NEAR_GOAL = 1
_CHANGED = 2


@numba.njit(cache=True, nogil=True)
def _mark_sources(labels: np.ndarray, seed: np.ndarray, active: np.ndarray, seeded: bool, source: np.ndarray) -> None:
    """Mark, in the padded uint8 ``source``, the goal cells (``_NEAR_GOAL``) and, if ``seeded``, the cells whose seed
    ``(ny, nx)`` (clipped to [0, 1]) disagrees with their label now (``_CHANGED``): a goal not at 1, an obstacle not
    at 0, or a goal-connected free cell at 1 (a former goal) or below ``TINY`` (a former wall or cut-off cell).

    A converged field of the same labels marks nothing but the goals, so the marks are the cells where labels
    changed, found from the seed alone (a field does not carry its labels).
    """
    ny, nx = labels.shape
    for iy in range(ny):
        for ix in range(nx):
            lab = labels[iy, ix]
            mark = _NEAR_GOAL if lab == GOAL else 0
            if seeded:
                s = seed[iy, ix]
                if lab == GOAL:
                    changed = s != 1.0
                elif lab == OBSTACLE:
                    changed = s != 0.0
                else:
                    changed = active[iy + 1, ix + 1] == 1 and (s >= 1.0 or s < harmonic_mg.TINY)
                if changed:
                    mark = _CHANGED
            source[iy + 1, ix + 1] = mark


def _local_cells(
    labels: np.ndarray, seed: np.ndarray | None, active: np.ndarray, n_active: int
) -> tuple[np.ndarray, np.ndarray]:
    """The cells of the multigrid's local sweeps: active cells near a goal or a changed cell; near a changed cell
    only, if those are too many; none, if those are too many too (``LOCAL_SHARE``)."""
    source = np.zeros(active.shape, dtype=np.uint8)
    _mark_sources(labels, labels if seed is None else seed, active, seed is not None, source)
    cap = n_active // harmonic_mg.LOCAL_SHARE
    for level in (_NEAR_GOAL, _CHANGED):
        rows, cols = harmonic_mg.hot_cells(active, source, level, harmonic_mg.LOCAL_RADIUS)
        if rows.size <= cap:
            return rows, cols
    empty = np.zeros(0, dtype=np.int64)
    return empty, empty


def _default_max_sweeps(shape: tuple[int, int]) -> int:
    # The solution front crosses about two cells per red-black sweep, and the far field of an office map converges
    # only after it has arrived, so the budget scales with the grid's perimeter rather than its area.
    return 20 * (shape[0] + shape[1]) + 2000


def _default_max_cycles(shape: tuple[int, int]) -> int:
    # Office maps need 14 cycles at 256**2 and 18 at 1024**2, a folded one-cell corridor ~105 (every 2x2 block
    # straddles a wall); the margin grows with the levels, and still stops a pathological map within seconds.
    return 200 + 20 * max(shape).bit_length()


def _check_labels(labels: np.ndarray) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.dtype != LABEL_DTYPE:
        raise HarmonicInputError(f"harmonic.solve: labels must be int8 (FREE/OBSTACLE/GOAL), got dtype {labels.dtype}")
    if labels.ndim != 2:
        raise HarmonicInputError(f"harmonic.solve: labels must be 2-D (ny, nx), got shape {labels.shape}")
    if not ((labels == FREE) | (labels == OBSTACLE) | (labels == GOAL)).all():  # np.isin took 10x as long
        raise HarmonicInputError("harmonic.solve: labels may only hold FREE (0), OBSTACLE (1) or GOAL (2)")
    return np.ascontiguousarray(labels)


def _check_count(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise HarmonicInputError(f"harmonic.solve: {name} must be an integer >= 0, got {value!r}")
    return int(value)


def _seed(init: HarmonicField | np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The seed ``v`` ``(ny, nx)`` from ``init``, clipped to ``[0, 1]``; rejects bad shapes, types, NaN and inf."""
    raw = init.v if isinstance(init, HarmonicField) else init
    try:
        seed = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise HarmonicInputError(f"harmonic.solve: init must be a HarmonicField or a float array ({exc})") from None
    if seed.shape != labels.shape:
        raise HarmonicInputError(f"harmonic.solve: init has shape {seed.shape}, labels have {labels.shape}")
    if not np.isfinite(seed[labels == FREE]).all():
        raise HarmonicInputError("harmonic.solve: init holds NaN or inf on free cells")
    return np.clip(seed, 0.0, 1.0)


def solve(
    labels: np.ndarray,
    *,
    init: HarmonicField | np.ndarray | None = None,
    method: Method = "multigrid",
    tol: float = 1e-8,
    max_cycles: int | None = None,
    max_sweeps: int | None = None,
    omega: float | None = None,
) -> HarmonicField:
    """Solve Laplace's equation on the free cells of ``labels`` for ``v = 1 - phi`` (see the module docstring).

    ``labels``: int8 ``(ny, nx)`` with FREE / OBSTACLE / GOAL, indexed ``[iy, ix]``; outside the grid is obstacle.
    ``init``: a previous :class:`HarmonicField` or a float ``v`` array ``(ny, nx)`` to warm-start from (default None,
    a cold start). Only its values on cells that are free and goal-connected now are used, clipped to ``[0, 1]``;
    it must be finite on free cells.
    ``method``: ``"multigrid"`` (default) or ``"sor"``.
    ``tol``: relative stopping tolerance (default 1e-8): stop once no cell changed by more than ``tol * v`` in a
    multigrid cycle or SOR sweep. Must be in [1e-14, 1).
    ``max_cycles`` (multigrid only; default ``200 + 20 * bit_length(max(ny, nx))``) and ``max_sweeps`` (SOR only;
    default ``20 * (ny + nx) + 2000``): the budget; hitting it gives ``converged=False``.
    ``omega`` (SOR only): relaxation factor in (0, 2); default None, Young's optimum for these labels' masked
    operator, estimated on every call (also on a warm start: a previous field's omega may be stale).
    Bad input raises :class:`HarmonicInputError` (a ``ViewpointError``) with a one-line message.
    """
    t0 = time.perf_counter()
    labels = _check_labels(labels)
    if method not in METHODS:
        raise HarmonicInputError(f"harmonic.solve: method must be one of {', '.join(METHODS)}, got {method!r}")
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not (1e-14 <= tol < 1.0):
        raise HarmonicInputError(f"harmonic.solve: tol must be a number in [1e-14, 1), got {tol!r}")
    if method == "multigrid" and (omega is not None or max_sweeps is not None):
        raise HarmonicInputError("harmonic.solve: omega and max_sweeps apply to method 'sor' only")
    if method == "sor" and max_cycles is not None:
        raise HarmonicInputError("harmonic.solve: max_cycles applies to method 'multigrid' only")
    if omega is not None and (isinstance(omega, bool) or not isinstance(omega, numbers.Real) or not 0.0 < omega < 2.0):
        raise HarmonicInputError(f"harmonic.solve: omega must be a number in (0, 2), got {omega!r}")
    ny, nx = labels.shape

    storage = harmonic_mg.padded_shape(ny, nx)
    v = np.zeros(storage)
    seed = None if init is None else _seed(init, labels)
    seeded = seed is not None
    if seed is not None:
        v[1 : ny + 1, 1 : nx + 1] = seed
    active = np.zeros(storage, dtype=np.uint8)
    n_active = _setup(labels, v, active)

    cycles = 0
    local_cells = box_cells = box_cycles = 0
    if method == "multigrid":
        budget = _default_max_cycles(labels.shape) if max_cycles is None else _check_count("max_cycles", max_cycles)
        if seeded:
            _fill_unseeded(v, active)
        else:
            v[active == 1] = 1.0
        omega = 1.0
        if n_active == 0:
            cycles, sweeps, converged, max_update = 0, 0, True, 0.0
        else:
            rows, cols = _local_cells(labels, seed, active, n_active)
            local_cells = int(rows.size)
            cycles, sweeps, converged, max_update, box_cells, box_cycles = harmonic_mg.solve(
                v, active, float(tol), budget, not seeded, rows, cols
            )
    else:
        budget = _default_max_sweeps(labels.shape) if max_sweeps is None else _check_count("max_sweeps", max_sweeps)
        if omega is None:
            omega = harmonic_sor.omega_from_rho(harmonic_sor.rho_jacobi(active)) if n_active else 1.0
        if n_active == 0:
            sweeps, converged, max_update = 0, True, 0.0
        else:
            sweeps, converged, max_update = harmonic_sor.sor(v, active, float(omega), float(tol), budget)

    v = np.ascontiguousarray(v[1 : ny + 1, 1 : nx + 1])
    v.setflags(write=False)
    phi = 1.0 - v
    phi.setflags(write=False)
    return HarmonicField(
        phi=phi,
        v=v,
        method=method,
        cycles=int(cycles),
        sweeps=int(sweeps),
        converged=bool(converged),
        omega=float(omega),
        max_update=float(max_update),
        seconds=time.perf_counter() - t0,
        warm=seeded,
        local_cells=local_cells,
        box_cells=int(box_cells),
        box_cycles=int(box_cycles),
    )


def warmup() -> None:
    """JIT-compile (or load from the numba cache) every kernel of both methods on a tiny grid."""
    labels = np.zeros((6, 7), dtype=LABEL_DTYPE)
    labels[2, 3] = OBSTACLE
    labels[4, 4] = GOAL
    for method in METHODS:
        field = solve(labels, method=method)
        solve(labels, init=field, method=method)
