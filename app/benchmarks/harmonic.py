"""Benchmark of ``core.harmonic.solve`` (both methods) against pyamg and scipy's direct solve, on issue 11's maps.

Every time comes with its ratio to an anchor measured in the same run: a cold solve against pyamg (Ruge-Stuben on
the ``v`` form, setup included) and against spsolve; a warm re-solve against a cold solve of the same changed map,
timed in turn with it. Ratios are of the best wall times and, as ``cpu_ratio_*``, of the smallest process CPU times,
which a loaded machine disturbs less (the solvers timed here run on one thread, but for any BLAS call inside
pyamg).
Every field comes with accuracy columns against spsolve on the goal-connected cells (see :func:`accuracy`).

Maps (int8 labels indexed ``[iy, ix]``, see ``core.grid``): ``rects_map(n)`` is an open ``n x n`` room with six
rectangular obstacles and one goal block; ``rooms_map(n)`` is an office grid of 32-cell rooms separated by 2-cell
walls with a 4-cell door in the middle of every wall and a 4x4 goal in the corner room. ``reference_v`` is the
independent reference: ``scipy.sparse.linalg.spsolve`` on the masked 5-point Laplacian, solved for ``v = 1 - phi``.
scipy and pyamg are test/benchmark dependencies only; they are imported lazily here and never by ``core``.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from core import harmonic
from core.errors import ViewpointError
from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE

ROOM = 32
WALL = 2
DOOR = 4

# At 1024**2 a direct solve takes seconds and ~2 GB and SOR ~10 s: best of 2 there (SOR once), best of 3 below.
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


def goal_connected(labels: np.ndarray) -> np.ndarray:
    """Bool ``(ny, nx)``: free cells whose 4-connected component of non-obstacle cells holds a goal."""
    import scipy.ndimage as ndi

    comp, _ = ndi.label(labels != OBSTACLE)
    with_goal = np.unique(comp[labels == GOAL])
    return (labels == FREE) & np.isin(comp, with_goal[with_goal > 0])


def accuracy(v: np.ndarray, ref: np.ndarray, connected: np.ndarray) -> dict:
    """Accuracy columns of a field ``v`` against the direct solve ``ref`` (both ``(ny, nx)``) on ``connected`` cells.

    ``error_decades``: largest ``|log10 v - log10 ref|`` over connected cells where both are above 1e-300 (finite,
    so the row stays valid JSON); ``nonpositive_cells``: connected cells with ``v <= 0`` or not finite, which no
    error in decades can describe; ``stuck_cells``: connected cells with no strictly larger 8-neighbour, where a
    greedy descent stops short of the goal.
    """
    ok = connected & (ref > 1e-300) & (v > 1e-300) & np.isfinite(v)
    err = float(np.max(np.abs(np.log10(v[ok]) - np.log10(ref[ok])), initial=0.0))
    ny, nx = v.shape
    pad = np.pad(np.where(np.isfinite(v), v, -np.inf), 1, constant_values=-np.inf)
    best = np.full(v.shape, -np.inf)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                best = np.maximum(best, pad[1 + dy : 1 + dy + ny, 1 + dx : 1 + dx + nx])
    return {
        "error_decades": err,
        "nonpositive_cells": int((connected & ~(v > 0)).sum()),
        "stuck_cells": int((connected & ~(best > v)).sum()),
    }


def pyamg_v(labels: np.ndarray) -> np.ndarray:
    """``v`` ``(ny, nx)`` from pyamg's Ruge-Stuben solver on the masked Laplacian, ``tol=1e-8`` relative to ``|b|``."""
    try:
        import pyamg
    except ImportError:
        raise ViewpointError("bench harmonic: pyamg (the anchor) is not installed; pip install pyamg") from None
    a, b, free = masked_laplacian(labels)
    v = np.zeros(labels.shape)
    v[labels == GOAL] = 1.0
    if b.size:
        v[free] = pyamg.ruge_stuben_solver(a.tocsr()).solve(b, tol=1e-8)
    return v


def add_obstacle(labels: np.ndarray, size: int = 3) -> np.ndarray:
    """A copy of ``labels`` with a ``size x size`` obstacle (a chair, a person) on the all-free block nearest the
    map's centre (unchanged if there is none)."""
    changed = labels.copy()
    fits = np.lib.stride_tricks.sliding_window_view(labels == FREE, (size, size)).all(axis=(2, 3))
    if fits.any():
        iy, ix = np.nonzero(fits)
        k = np.argmin(np.hypot(iy - labels.shape[0] / 2, ix - labels.shape[1] / 2))
        changed[iy[k] : iy[k] + size, ix[k] : ix[k] + size] = OBSTACLE
    return changed


def _timed(fn):
    """Run ``fn`` once; return its wall time (s), the process's CPU time during it (s) and its result."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def _best(fn, repeats: int):
    """Run ``fn`` ``repeats`` times; return the fastest wall time (s), the smallest CPU time (s), the last result.

    CPU time is the steadier figure on a shared machine: a kernel that waits for a core is not charged for it.
    """
    wall, cpu, out = np.inf, np.inf, None
    for _ in range(repeats):
        w, c, out = _timed(fn)
        wall, cpu = min(wall, w), min(cpu, c)
    return wall, cpu, out


def _cold_rows(kind: str, n: int, labels: np.ndarray, repeats: int, methods: tuple[harmonic.Method, ...]) -> list[dict]:
    """Anchors (spsolve, pyamg) and cold solves of ``labels``, each with accuracy columns and ratios to the anchors."""
    base = {"map": kind, "grid": f"{n}x{n}", "repeats": repeats}
    connected = goal_connected(labels)
    t_ref, _, ref = _best(lambda: reference_v(labels), repeats)
    t_amg, c_amg, amg = _best(lambda: pyamg_v(labels), repeats)
    v_min = float(ref[connected & (ref > 0)].min())
    rows = [
        {
            **base,
            "name": f"harmonic spsolve {kind} {n}",
            "value": t_ref * 1e3,
            "unit": "ms",
            "decades_spanned": -float(np.log10(v_min)),
        },
        {
            **base,
            "name": f"harmonic pyamg {kind} {n}",
            "value": t_amg * 1e3,
            "unit": "ms",
            "ratio_vs_spsolve": t_amg / t_ref,
            **accuracy(amg, ref, connected),
        },
    ]
    for method in methods:
        runs = 1 if method == "sor" and n >= _BIG else repeats
        t, c, field = _best(functools.partial(harmonic.solve, labels, method=method), runs)
        rows.append(
            {
                **base,
                "name": f"harmonic cold {method} {kind} {n}",
                "value": t * 1e3,
                "unit": "ms",
                "repeats": runs,
                "ratio_vs_pyamg": t / t_amg,
                "cpu_ratio_vs_pyamg": c / c_amg,
                "ratio_vs_spsolve": t / t_ref,
                "method": field.method,
                "cycles": field.cycles,
                "sweeps": field.sweeps,
                "local_cells": field.local_cells,
                "converged": field.converged,
                **accuracy(field.v, ref, connected),
            }
        )
    return rows


def _warm_rows(kind: str, n: int, labels: np.ndarray, repeats: int, method: harmonic.Method) -> list[dict]:
    """Warm re-solves after a one-cell goal move and after an added obstacle, each against a cold solve of the same
    changed map in the same run (the anchor), with accuracy against a direct solve of the changed map."""
    base = {"map": kind, "grid": f"{n}x{n}", "repeats": repeats, "method": method}
    previous = harmonic.solve(labels, method=method)
    rows = []
    for change, changed in (("goal moved 1 cell", move_goal(labels, 0, 1)), ("obstacle added", add_obstacle(labels))):
        # Interleaved, so that a change of the machine's load between the two series cannot bias the ratio.
        t_cold = c_cold = t_warm = c_warm = np.inf
        for _ in range(repeats):
            w, c, cold = _timed(functools.partial(harmonic.solve, changed, method=method))
            t_cold, c_cold = min(t_cold, w), min(c_cold, c)
            w, c, warm = _timed(functools.partial(harmonic.solve, changed, init=previous, method=method))
            t_warm, c_warm = min(t_warm, w), min(c_warm, c)
        ref = reference_v(changed)
        connected = goal_connected(changed)
        seed_error = accuracy(previous.v, ref, connected)["error_decades"]
        rows.append(
            {
                **base,
                "name": f"harmonic warm {method} ({change}) {kind} {n}",
                "value": t_warm * 1e3,
                "unit": "ms",
                "ratio_vs_cold": t_warm / t_cold,
                "cpu_ratio_vs_cold": c_warm / c_cold,
                "cold_ms": t_cold * 1e3,
                "cycles": warm.cycles,
                "cold_cycles": cold.cycles,
                "sweeps": warm.sweeps,
                "cold_sweeps": cold.sweeps,
                "local_cells": warm.local_cells,
                "box_cycles": warm.box_cycles,
                "box_cells": warm.box_cells,
                "converged": warm.converged,
                "seed_error_decades": seed_error,
                **(
                    {"cold_cycles_to_seed_error": _cycles_to(changed, ref, connected, seed_error, cold.cycles)}
                    if method == "multigrid"
                    else {}
                ),
                **accuracy(warm.v, ref, connected),
            }
        )
    return rows


def _cycles_to(labels: np.ndarray, ref: np.ndarray, connected: np.ndarray, error: float, cycles: int) -> int:
    """The fewest cycles after which a cold multigrid solve of ``labels`` is within ``error`` decades of ``ref`` on the
    ``connected`` cells (bisection over ``max_cycles``, at most ``cycles``, the cold solve's count).

    A warm start saves about these cycles and no more if, from its seed's error on, it converges as a cold solve
    does from that error on: the floor of a warm re-solve's cycle count is about ``cycles`` minus this.
    """
    lo, hi = 0, cycles
    while lo < hi:
        mid = (lo + hi) // 2
        field = harmonic.solve(labels, max_cycles=mid)
        if (
            accuracy(field.v, ref, connected)["error_decades"] <= error
            and (field.v[connected & (ref > 1e-300)] > 0).all()
        ):
            hi = mid
        else:
            lo = mid + 1
    return lo


def run(quick: bool = False) -> list[dict]:
    """Cold solves against pyamg and spsolve, and warm re-solves against cold ones, on the issue-11 maps.

    Maps: rooms 256**2, open (rects) 256**2 and, unless ``quick``, rooms 1024**2. Every time is the best of
    ``_BEST_OF`` runs (two at 1024**2 and when ``quick``; SOR runs once at 1024**2). SOR is timed cold at every
    size and warm at 256**2 only (its warm starts are documented not to pay).
    """
    harmonic.warmup()
    cases = [("rooms", 256, rooms_map), ("rects", 256, rects_map)] + ([] if quick else [("rooms", _BIG, rooms_map)])
    results: list[dict] = []
    for kind, n, build in cases:
        labels = build(n)
        repeats = 2 if quick or n >= _BIG else _BEST_OF
        results += _cold_rows(kind, n, labels, repeats, harmonic.METHODS)
        if kind == "rooms":
            results += _warm_rows(kind, n, labels, repeats, "multigrid")
            if n < _BIG:
                results += _warm_rows(kind, n, labels, repeats, "sor")
    return results


if __name__ == "__main__":
    import json
    import sys

    for row in run(quick="--quick" in sys.argv):
        print(json.dumps(row))
