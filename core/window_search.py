"""Windowed Swain & Ballard intersection search of a model rg histogram over a cylinder panorama.

Every w×h window position in a search area is scored with Σ min(I, M), I the window's unit-mass rg histogram and M
the model's. Horizontally the panorama is a ring: a window at x covers columns x … x+w−1 modulo W, so windows may
straddle the 360° seam and there are W window x-positions. Vertically it does not wrap: y runs over 0 … H−h.

Exactness
---------
Scores are computed from integer counts. The model is held as integer weights q_k with total Q (its own counts, or
a unit-mass float histogram quantised to 2⁻²⁴), a window as integer counts c_k with total N, and

    score = Σ_k min(c_k·Q, q_k·N) / (N·Q)

is an exact int64 sum followed by one correctly rounded division. The fast search and the naive reference compute
the counts differently but share :func:`_score`, so their score maps are bit-for-bit equal and so are their best
windows (ties go to the first window in row-major order of the score map).

Speed
-----
The fast path slides column histograms (Perreault & Hébert): one h-tall histogram per column, moved down a row by
removing one pixel and adding one, and a window histogram moved right by adding one column and removing one. Only
bins where the model is non-zero are kept (others cannot add to the intersection), plus the count of usable pixels.
Cost is O(area pixels + window positions × non-zero model bins), independent of the window size: at 1440×360 with
50×50 windows and 17 model bins, about 2.4 ms to gather and slide the columns and 13 ns per window (8.3–9.5 ms for
the whole ring, 0.4 ms for a 200×150 area). Measured and not kept (same exact scores, no faster on the 2-core
machine): bins outermost with prefix sums over the columns, so windows are the vector lanes (the serial scan alone
costs 2.5 ms); eight row bands as lanes (their column histograms leave the cache); window counts in fixed blocks of
8 or 32 bins (numba unrolls them into scalar code); exact float64 scores instead of int64; numba ``parallel`` over
row blocks (no gain in wall time on the shared cores, 2–5 % less CPU).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from core.histogram import DARK, DEFAULT_SPEC, RgSpec, rg_bins, rg_bins_rect

#: A float model histogram is quantised to integers with this total mass (resolution 6e-8 per bin).
MODEL_SCALE = 1 << 24


@dataclass(frozen=True, slots=True)
class SearchArea:
    """The window positions searched: top-left x in x0 … x0+nx−1 (mod the width W), y in y0 … y0+ny−1.

    The pixels these windows cover are :meth:`pixel_rect`. The score map of a search has shape (ny, nx).
    """

    x0: int
    y0: int
    nx: int
    ny: int

    def pixel_rect(self, window: tuple[int, int], width: int) -> tuple[int, int, int, int]:
        """The (x, y, w, h) pixel rectangle covered (px); x + w may exceed ``width`` (it then wraps across the seam)."""
        w, h = window
        return (self.x0, self.y0, min(width, self.nx + w - 1), self.ny + h - 1)


@dataclass(frozen=True, slots=True, eq=False)
class SearchResult:
    """The best window of a search and the score map it was chosen from.

    ``x``, ``y`` (px) are the best window's **top-left** pixel, ``x`` in [0, W); ``window`` is its (w, h) (px);
    ``score`` ∈ [0, 1] its intersection. ``scores`` (ny, nx) float32 holds the score of the window at
    (``area.x0`` + j mod W, ``area.y0`` + i) in ``scores[i, j]`` (the console's "match distribution").
    ``image_width`` is W, for the seam arithmetic.
    """

    x: int
    y: int
    window: tuple[int, int]
    score: float
    area: SearchArea
    image_width: int
    scores: np.ndarray = field(repr=False)

    @property
    def centre_column(self) -> float:
        """The fractional column coordinate of the best window's centre, in [0, W) (see ``column_to_heading``)."""
        return (self.x + (self.window[0] - 1) / 2.0) % self.image_width

    @property
    def centre_row(self) -> float:
        """The fractional row coordinate of the best window's centre."""
        return self.y + (self.window[1] - 1) / 2.0


def full_area(width: int, height: int, window: tuple[int, int] = (50, 50)) -> SearchArea:
    """Every window position of a ``width`` × ``height`` panorama (acquisition): W x-positions around the ring."""
    _, h = _check_window(width, height, window)
    return SearchArea(0, 0, width, height - h + 1)


def tracking_area(
    width: int,
    height: int,
    last_xy: tuple[int, int],
    window: tuple[int, int] = (50, 50),
    size: tuple[int, int] = (200, 150),
) -> SearchArea:
    """The ``size`` = (width, height) px search area centred on the last match's window (top-left ``last_xy``, px).

    Only windows that lie entirely inside the area are searched, so a 200×150 area and 50×50 windows give 151×101
    positions, centred on the last one. The area wraps across the seam and is shifted (not shrunk) to stay inside
    the image vertically; it is clamped to the image when larger.
    """
    w, h = _check_window(width, height, window)
    nx = min(width, max(1, size[0] - w + 1))
    ny = min(height - h + 1, max(1, size[1] - h + 1))
    x0 = (int(last_xy[0]) - (nx - 1) // 2) % width if nx < width else 0
    y0 = min(max(int(last_xy[1]) - (ny - 1) // 2, 0), height - h + 1 - ny)
    return SearchArea(x0, y0, nx, ny)


def search(
    bins: np.ndarray, model: np.ndarray, window: tuple[int, int] = (50, 50), area: SearchArea | None = None
) -> SearchResult:
    """Score every window of ``area`` (default: the whole ring) with the fast exact kernel.

    ``bins`` is the (H, W, 2) int16 bin image of the panorama (:func:`core.histogram.rg_bins`); ``model`` is a
    (2B,) histogram, either integer counts or a float histogram of any positive mass.
    """
    bins, lut, q, total, area = _prepare(bins, model, window, area)
    scores = np.empty((area.ny, area.nx), dtype=np.float64)
    _search_kernel(bins, lut, q, total, window[0], window[1], area.x0, area.nx, area.y0, area.ny, scores)
    return _result(scores, window, area, bins.shape[1])


def search_image(
    image: np.ndarray,
    model: np.ndarray,
    window: tuple[int, int] = (50, 50),
    area: SearchArea | None = None,
    spec: RgSpec = DEFAULT_SPEC,
) -> SearchResult:
    """:func:`search` on an (H, W, 3) uint8 RGB panorama, binning (``spec``) only the pixels ``area``'s windows cover.

    The result is the one :func:`search` gives on ``rg_bins(image, spec)`` (the same scores, best window and
    coordinates): a pixel's bins do not depend on its neighbours, so the covered rectangle (unrolled across the seam)
    is binned alone and searched as a strip whose windows do not wrap. A 200×150 tracking area of a 1440×360
    panorama bins 30 000 pixels instead of 518 400.
    """
    H, W = image.shape[:2]
    w, h = _check_window(W, H, window)
    area = full_area(W, H, window) if area is None else area
    x0, y0, n_columns, n_rows = area.pixel_rect((w, h), W)
    if n_columns == W:  # the whole ring: its windows wrap, so it is searched as it is
        return search(rg_bins(image, spec), model, window, area)
    if not (0 <= x0 < W and y0 >= 0 and y0 + n_rows <= H and area.nx >= 1 and area.ny >= 1):
        raise ValueError(f"search area {area} does not fit a {W}×{H} panorama with {w}×{h} windows")
    strip = rg_bins_rect(image, (x0, y0, n_columns, n_rows), spec)  # (n_rows, nx + w − 1, 2): no window wraps
    found = search(strip, model, window, SearchArea(0, 0, area.nx, area.ny))
    return replace(found, x=(x0 + found.x) % W, y=y0 + found.y, area=area, image_width=W)


def naive_search(
    bins: np.ndarray, model: np.ndarray, window: tuple[int, int] = (50, 50), area: SearchArea | None = None
) -> SearchResult:
    """The reference for :func:`search`: each window's histogram by direct counting of its pixels (slow).

    Same arguments and result; the score maps are bit-for-bit equal.
    """
    bins, lut, q, total, area = _prepare(bins, model, window, area)
    W = bins.shape[1]
    w, h = window
    model_bins = np.flatnonzero(lut >= 0)
    scores = np.empty((area.ny, area.nx), dtype=np.float64)
    for i in range(area.ny):
        y = area.y0 + i
        for j in range(area.nx):
            columns = (area.x0 + j + np.arange(w)) % W
            patch = bins[y : y + h][:, columns].reshape(-1, 2)
            usable = patch[patch[:, 0] != DARK]
            counts = np.bincount(usable.reshape(-1), minlength=lut.shape[0])
            window_counts = np.append(counts[model_bins], usable.shape[0]).astype(np.int64)
            scores[i, j] = _score(window_counts, q, total)
    return _result(scores, window, area, W)


def warmup() -> None:
    """Compile (or load from numba's cache) every kernel on a tiny image, so no JIT happens in the control loop."""
    image = np.zeros((6, 8, 3), dtype=np.uint8)
    image[..., 0] = 200
    image[:, 5:, 2] = 150
    bins = rg_bins(image, RgSpec())
    model = np.bincount(bins[:2, :3].reshape(-1), minlength=RgSpec().n_bins)
    for method in (search, naive_search):
        method(bins, model, (3, 2))


def _check_window(width: int, height: int, window: tuple[int, int]) -> tuple[int, int]:
    w, h = int(window[0]), int(window[1])
    if not (1 <= w <= width and 1 <= h <= height):
        raise ValueError(f"search window {w}×{h} does not fit a {width}×{height} panorama")
    return w, h


def _prepare(
    bins: np.ndarray, model: np.ndarray, window: tuple[int, int], area: SearchArea | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, SearchArea]:
    """Validate; turn the model into a lookup (bin → compact index or −1) and integer weights with their total."""
    if bins.ndim != 3 or bins.shape[2] != 2 or bins.dtype != np.int16:
        raise ValueError(f"expected an (H, W, 2) int16 bin image, got shape {bins.shape} dtype {bins.dtype}")
    H, W = bins.shape[:2]
    w, h = _check_window(W, H, window)
    area = full_area(W, H, window) if area is None else area
    fits = 0 <= area.x0 < W and 1 <= area.nx <= W and area.y0 >= 0 and area.ny >= 1 and area.y0 + area.ny + h - 1 <= H
    if not fits:
        raise ValueError(f"search area {area} does not fit a {W}×{H} panorama with {w}×{h} windows")
    model = np.ravel(model)
    if bins.max(initial=DARK) >= model.shape[0]:
        raise ValueError(f"bin image has bins beyond the model histogram's {model.shape[0]}")
    if np.any(model < 0) or not model.sum() > 0:
        raise ValueError("model histogram must be non-negative with positive mass")
    if np.issubdtype(model.dtype, np.integer) and 2 * w * h * int(model.sum()) * model.shape[0] < 1 << 62:
        weights = model.astype(np.int64)
    else:  # float model, or integer counts so large that c·Q could overflow int64
        weights = np.rint(model.astype(np.float64) * (MODEL_SCALE / float(model.sum()))).astype(np.int64)
    nonzero = np.flatnonzero(weights)
    lut = np.full(model.shape[0], -1, dtype=np.int32)
    lut[nonzero] = np.arange(nonzero.shape[0], dtype=np.int32)
    return np.ascontiguousarray(bins), lut, weights[nonzero], int(weights.sum()), area


def _result(scores: np.ndarray, window: tuple[int, int], area: SearchArea, width: int) -> SearchResult:
    i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    return SearchResult(
        x=(area.x0 + int(j)) % width,
        y=area.y0 + int(i),
        window=(int(window[0]), int(window[1])),
        score=float(scores[i, j]),
        area=area,
        image_width=width,
        scores=scores.astype(np.float32),
    )


@njit(cache=True, nogil=True)
def _score(window_counts: np.ndarray, q: np.ndarray, total: int) -> float:
    """Σ min(c_k/N, q_k/Q) exactly. ``window_counts`` (K+1,) int64 = counts of the model's K bins, usable pixels."""
    K = q.shape[0]
    n = 2 * window_counts[K]  # each usable pixel counts once in r and once in g
    if n == 0:
        return 0.0
    acc = np.int64(0)
    for k in range(K):
        acc += min(window_counts[k] * total, q[k] * n)
    return float(acc / (n * np.int64(total)))


#: In a compact pixel image, marks a dark pixel (−1 marks a usable pixel whose bin is not in the model).
_COMPACT_DARK = -2


@njit(cache=True, nogil=True)
def _compact_pixels(bins: np.ndarray, lut: np.ndarray, x0: int, n_columns: int, y0: int, n_rows: int) -> np.ndarray:
    """The area's pixels as (n_rows, n_columns, 2) int16 compact model-bin indices, columns unrolled from x0 mod W."""
    W = bins.shape[1]
    out = np.empty((n_rows, n_columns, 2), dtype=np.int16)
    for row in range(n_rows):
        x = x0
        for c in range(n_columns):
            r = bins[y0 + row, x, 0]
            if r == DARK:
                out[row, c, 0] = _COMPACT_DARK
                out[row, c, 1] = -1
            else:
                out[row, c, 0] = lut[r]
                out[row, c, 1] = lut[bins[y0 + row, x, 1]]
            x += 1
            if x == W:
                x = 0
    return out


@njit(cache=True, nogil=True, inline="always")
def _move_pixel(columns: np.ndarray, c: int, pixel: np.ndarray, sign: int) -> None:
    """Add (sign +1) or remove (−1) a compact pixel (2,) in column histogram ``c``; the last slot counts pixels."""
    k_r = pixel[0]
    if k_r == _COMPACT_DARK:
        return
    columns[c, columns.shape[1] - 1] += sign
    if k_r >= 0:
        columns[c, k_r] += sign
    k_g = pixel[1]
    if k_g >= 0:
        columns[c, k_g] += sign


@njit(cache=True, nogil=True)
def _search_kernel(
    bins: np.ndarray,
    lut: np.ndarray,
    q: np.ndarray,
    total: int,
    w: int,
    h: int,
    x0: int,
    nx: int,
    y0: int,
    ny: int,
    out: np.ndarray,
) -> None:
    """Fill ``out`` (ny, nx) float64 with the scores of the windows at (x0 + j mod W, y0 + i), sliding histograms."""
    W = bins.shape[1]
    K = q.shape[0]
    n_columns = min(W, nx + w - 1)
    # Gathering the area once (seam unrolled, model bins looked up) keeps the sliding loops sequential and modulo-free.
    pixels = _compact_pixels(bins, lut, x0, n_columns, y0, ny + h - 1)
    # columns[c] = counts of the h pixels of area column c in the current row band, per model bin, then usable pixels
    columns = np.zeros((n_columns, K + 1), dtype=np.int32)
    for row in range(h):
        for c in range(n_columns):
            _move_pixel(columns, c, pixels[row, c], 1)
    window_counts = np.zeros(K + 1, dtype=np.int64)
    for i in range(ny):
        if i > 0:
            for c in range(n_columns):
                _move_pixel(columns, c, pixels[i - 1, c], -1)
                _move_pixel(columns, c, pixels[i + h - 1, c], 1)
        window_counts[:] = 0
        for c in range(w):
            for k in range(K + 1):
                window_counts[k] += columns[c % n_columns, k]
        out[i, 0] = _score(window_counts, q, total)
        # column c % n_columns: only a full ring (n_columns == W) wraps, and then area column c is image column x0 + c
        entering = w % n_columns
        for j in range(1, nx):
            leaving = j - 1  # the column the window just left
            for k in range(K + 1):
                window_counts[k] += columns[entering, k] - columns[leaving, k]
            out[i, j] = _score(window_counts, q, total)
            entering += 1
            if entering == n_columns:
                entering = 0
