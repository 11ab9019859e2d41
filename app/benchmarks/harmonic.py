"""Benchmark of ``core.harmonic.solve`` against scipy's direct solve, on open and office-like maps.

Maps (int8 labels indexed ``[iy, ix]``, see ``core.grid``): ``rects_map(n)`` is an open ``n x n`` room with six
rectangular obstacles and one goal block; ``rooms_map(n)`` is an office grid of 32-cell rooms separated by 2-cell
walls with a 4-cell door in the middle of every wall and a 4x4 goal in the corner room. ``reference_v`` is the
independent reference: ``scipy.sparse.linalg.spsolve`` on the masked 5-point Laplacian, solved for ``v = 1 - phi``.
scipy is a test/benchmark dependency only; it is imported lazily here and never by ``core``.
"""

from __future__ import annotations

import time

import numpy as np

from core import harmonic
from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE

ROOM = 32
WALL = 2
DOOR = 4

# A direct solve at 1024**2 takes seconds and ~2 GB; it is timed once there instead of best of 3.
_BEST_OF = 3
_BIG = 1024


def rooms_map(n: int) -> np.ndarray:
    """Office grid ``(n, n)``: 32-cell rooms, 2-cell walls, a 4-cell door mid-wall, goal cells [4:8, 4:8]."""
    labels = np.zeros((n, n), dtype=LABEL_DTYPE)
    period = ROOM + WALL
    walls = range(ROOM, n, period)
    for k in walls:
        labels[k : k + WALL, :] = OBSTACLE
        labels[:, k : k + WALL] = OBSTACLE
    for start in range(0, n, period):
        mid = (start + min(start + ROOM, n)) // 2
        door = slice(mid - DOOR // 2, mid + DOOR // 2)
        for k in walls:
            labels[door, k : k + WALL] = FREE
            labels[k : k + WALL, door] = FREE
    labels[4:8, 4:8] = GOAL
    return labels


def rects_map(n: int, seed: int = 1) -> np.ndarray:
    """Open room ``(n, n)`` with six random rectangles (sides n/10..n/4) and a goal block on the right half."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((n, n), dtype=LABEL_DTYPE)
    for _ in range(6):
        w, h = rng.integers(n // 10, n // 4, 2)
        x, y = rng.integers(0, n - w), rng.integers(0, n - h)
        labels[y : y + h, x : x + w] = OBSTACLE
    g = max(n // 16, 1)
    labels[n // 2 - g : n // 2 + g, n - 3 * g : n - g] = GOAL
    return labels


def move_goal(labels: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """A copy of ``labels`` with every goal cell shifted by ``(dy, dx)`` cells; old goal cells become free."""
    moved = labels.copy()
    gy, gx = np.nonzero(labels == GOAL)
    moved[gy, gx] = FREE
    moved[gy + dy, gx + dx] = GOAL
    return moved


def masked_laplacian(labels: np.ndarray):
    """The masked 5-point Laplacian on free cells (4 on the diagonal, -1 per free 4-neighbour) and the v right side.

    Returns ``(A, b, free)``: scipy CSC matrix ``(m, m)``, float64 ``b`` (m,) counting goal neighbours, and the bool
    ``(ny, nx)`` mask whose row-major order numbers the unknowns.
    """
    import scipy.sparse as sp

    ny, nx = labels.shape
    free = labels == FREE
    index = np.full(labels.shape, -1, dtype=np.int64)
    index[free] = np.arange(int(free.sum()))
    fy, fx = np.nonzero(free)
    rows = [index[fy, fx]]
    cols = [index[fy, fx]]
    vals = [np.full(fy.size, 4.0)]
    b = np.zeros(fy.size)
    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        jy, jx = fy + dy, fx + dx
        inside = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
        jyc, jxc = np.clip(jy, 0, ny - 1), np.clip(jx, 0, nx - 1)
        neighbour = np.where(inside, labels[jyc, jxc], OBSTACLE)
        is_free = neighbour == FREE
        rows.append(index[fy[is_free], fx[is_free]])
        cols.append(index[jyc[is_free], jxc[is_free]])
        vals.append(np.full(int(is_free.sum()), -1.0))
        b += neighbour == GOAL
    a = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(fy.size, fy.size))
    return a, b, free


def reference_v(labels: np.ndarray) -> np.ndarray:
    """``v = 1 - phi`` from a direct sparse solve (SuperLU), float64 ``(ny, nx)``: 1 at goals, 0 at obstacles."""
    import scipy.sparse.linalg as spla

    a, b, free = masked_laplacian(labels)
    v = np.zeros(labels.shape)
    v[labels == GOAL] = 1.0
    if b.size:
        v[free] = spla.spsolve(a, b) if b.size > 1 else b / a.toarray()[0, 0]
    return v


def decades_error(v: np.ndarray, ref: np.ndarray, floor: float = 1e-300) -> float:
    """Largest ``|log10 v - log10 ref|`` over cells with ``ref > floor`` (inf if ``v`` is not positive there)."""
    mask = ref > floor
    if not mask.any():
        return 0.0
    if not (v[mask] > 0).all():
        return float("inf")
    return float(np.max(np.abs(np.log10(v[mask]) - np.log10(ref[mask]))))


def _best(fn, repeats: int):
    """Run ``fn`` ``repeats`` times; return the fastest wall time (s) and the last result."""
    best = np.inf
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run(quick: bool = False) -> list[dict]:
    """Time cold and warm solves and spsolve on rects and rooms maps at 64**2, 256**2 (and 1024**2 unless quick)."""
    harmonic.warmup()
    sizes = (64, 256) if quick else (64, 256, _BIG)
    results: list[dict] = []
    for kind, build in (("rects", rects_map), ("rooms", rooms_map)):
        for n in sizes:
            labels = build(n)
            moved = move_goal(labels, 3, 3)
            repeats = 1 if n >= _BIG else _BEST_OF
            base = {"map": kind, "grid": f"{n}x{n}", "cells": n * n, "repeats": repeats}

            t_ref, ref = _best(lambda: reference_v(labels), repeats)
            ref_moved = reference_v(moved)
            v_range = ref[(labels == FREE) & (ref > 0)]
            results.append(
                {
                    **base,
                    "name": f"harmonic spsolve {kind} {n}",
                    "value": t_ref * 1e3,
                    "unit": "ms",
                    "v_min": float(v_range.min()),
                    "decades_spanned": float(-np.log10(v_range.min())),
                }
            )

            t_cold, cold = _best(lambda: harmonic.solve(labels), repeats)
            results.append(
                {
                    **base,
                    "name": f"harmonic cold {kind} {n}",
                    "value": t_cold * 1e3,
                    "unit": "ms",
                    "sweeps": cold.sweeps,
                    "converged": cold.converged,
                    "omega": cold.omega,
                    "ns_per_cell_sweep": t_cold / max(cold.sweeps, 1) / (n * n) * 1e9,
                    "error_decades_vs_spsolve": decades_error(cold.v, ref),
                    "phi_abs_error_vs_spsolve": float(np.max(np.abs(cold.phi - (1.0 - ref)))),
                    "speedup_vs_spsolve": t_ref / t_cold,
                }
            )

            t_warm, warm = _best(lambda: harmonic.solve(moved, init=cold), repeats)
            results.append(
                {
                    **base,
                    "name": f"harmonic warm (goal moved 3,3) {kind} {n}",
                    "value": t_warm * 1e3,
                    "unit": "ms",
                    "sweeps": warm.sweeps,
                    "converged": warm.converged,
                    "error_decades_vs_spsolve": decades_error(warm.v, ref_moved),
                    "speedup_vs_spsolve": t_ref / t_warm,
                    "speedup_vs_cold": t_cold / t_warm,
                }
            )

            t_same, same = _best(lambda: harmonic.solve(labels, init=cold), repeats)
            results.append(
                {
                    **base,
                    "name": f"harmonic warm (unchanged map) {kind} {n}",
                    "value": t_same * 1e3,
                    "unit": "ms",
                    "sweeps": same.sweeps,
                    "converged": same.converged,
                    "speedup_vs_cold": t_cold / t_same,
                }
            )
    return results


if __name__ == "__main__":
    import json
    import sys

    for row in run(quick="--quick" in sys.argv):
        print(json.dumps(row))
