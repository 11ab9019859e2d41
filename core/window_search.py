"""Windowed Swain & Ballard intersection search of a model rg histogram over a cylinder panorama.

Every w×h window position in a search area is scored with Σ min(I, M), I the window's unit-mass rg histogram and M
the model's. Horizontally the panorama is a ring: a window at x covers columns x … x+w−1 modulo W, so windows may
straddle the 360° seam and there are W window x-positions. Vertically it does not wrap: y runs over 0 … H−h.

Exactness
---------
Scores are computed from integer counts. The model is held as integer weights q_k with total Q (its own counts if
there are at most 2^24 of them, else it is quantised like a float histogram, to total 2^24), a window as integer
counts c_k with n = 2·N (each of its N usable pixels counts in r and in g), and

    score = Σ_k min(c_k·Q, q_k·n) / (n·Q)

is an exact int64 sum followed by one correctly rounded division. The fast search and the naive reference compute
the counts, and the sum, differently (the fast one as Q·Σ min(c_k, T_k) + Σ_{c_k > T_k} R_k with T_k, R_k =
divmod(q_k·n, Q), or in float64 lanes where every product and sum is an integer below 2^53: the same integer),
then divide as :func:`_score` does, so their score maps are bit-for-bit equal and so are their best windows (ties
go to the first window in row-major order of the score map).

Speed
-----
The fast path slides column histograms (Perreault & Hébert): one h-tall histogram per column, moved down a row by
removing one pixel and adding one, and a window histogram moved right by adding one column and removing one. Only
bins where the model is non-zero are kept (others cannot add to the intersection), plus the count of usable pixels,
in vectors of 32 int16 lanes (:mod:`core.search_vectors`): a column's change is two table rows, one per pixel; a
window's move one vector add and subtract; its score, when all its pixels are usable, a vector minimum, compare,
select and two sums with T and R fixed for the search (with dark pixels, min(c_k·Q, q_k·n) in exact float64 lanes).
Cost is O(area pixels + window positions × ⌈model bins / 31⌉), independent of the window size. At 1440×360 with 50×50
windows and 17 model bins (``viewpoint bench vision``, CPU time at load 13–20 on the 2-core machine): 4.1–4.9 ms for
the whole ring, 0.19–0.34 ms for a 200×150 area, where the scalar kernel before took 9.2 and 0.42 ms; with 1 % of the
pixels dark (most windows then have one), 6 ms against 9–10. The area is swept in strips of 512 windows so a
strip's histograms stay in the level-1 cache. Measured and not kept (same exact scores): bins outermost with prefix
sums over the columns, so windows are the vector lanes (the serial scan alone costs 2.5 ms); eight row bands as lanes
(their column histograms leave the cache); 32-bin blocks written as numba loops (numba leaves LLVM's SLP vectoriser
off, so they compile to scalar code) or as loops with a run-time trip count (set-up per window); prefix sums of the
column histograms (memory-bound: 2× the sliding window); one-hot lanes by broadcast and compare (one port does both:
2× the table rows); every window summed in float64 (1.4×); the strips in numba ``prange`` on both cores (same scores;
at load 16 the kernel's CPU time went from 4.1 to 7.1 ms and its wall time from 6.1 to 19 ms: the threads wait for
the busy cores).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from core.histogram import DARK, DEFAULT_SPEC, RgSpec, rg_bins, rg_bins_rect
from core.search_vectors import LANES, USABLE, move_rows, score_windows

#: A float model histogram (or one of more counts) is quantised to integers with this total mass (resolution 6e-8 per
#: bin). At most 2^24, so with windows below 2^28 pixels every product and sum the kernel forms, q_k·n ≤ Q·n < 2^53,
#: is exact in float64.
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
    w, h = window
    if w * h >= 1 << 28:
        raise ValueError(f"search window {w}×{h} has 2^28 pixels or more")
    n_columns = area.nx + w - 1  # the full ring too: its last w − 1 columns repeat its first, so no window wraps
    blocks = -(-q.shape[0] // _BINS_PER_BLOCK)
    columns = (area.x0 + np.arange(n_columns)) % bins.shape[1]  # area column → image column
    B = lut.shape[0] // 2
    if not _valid_bins(bins, area.x0, n_columns, area.y0, area.ny + h - 1, B):
        raise ValueError(f"bin image has r bins outside [0, {B}), g bins outside [{B}, {2 * B}) or pixels dark in one "
                         "plane only")
    # A window count is at most w·h: below 2^16, int16 lanes hold it (read as unsigned), 32 to a 512-bit vector.
    changes = _pixel_changes(lut, blocks, np.zeros(0, dtype=np.int16 if w * h < 1 << 16 else np.int32))
    scores = np.empty((area.ny, area.nx), dtype=np.float32)
    best, score = _search_kernel(bins, changes, B, columns, area.y0, q, total, w, h, scores)
    return _result(scores, divmod(best, area.nx), score, window, area, bins.shape[1])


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
    if bins.max(initial=DARK) >= lut.shape[0] or bins.min(initial=DARK) < DARK:
        raise ValueError(f"bin image has bins outside [{DARK}, {lut.shape[0]})")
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
    best = divmod(int(np.argmax(scores)), area.nx)
    return _result(scores.astype(np.float32), best, float(scores[best]), window, area, W)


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
    if not np.all(np.isfinite(model)) or np.any(model < 0) or not model.sum() > 0:
        raise ValueError("model histogram must be non-negative with positive mass")
    if np.issubdtype(model.dtype, np.integer) and int(model.sum()) <= MODEL_SCALE:
        weights = model.astype(np.int64)
    else:  # float model, or integer counts so many that the kernel's 32-bit remainder sums could overflow
        weights = np.rint(model.astype(np.float64) * (MODEL_SCALE / float(model.sum()))).astype(np.int64)
    nonzero = np.flatnonzero(weights)
    lut = np.full(model.shape[0], -1, dtype=np.int32)
    lut[nonzero] = np.arange(nonzero.shape[0], dtype=np.int32)
    return np.ascontiguousarray(bins), lut, weights[nonzero], int(weights.sum()), area


def _result(
    scores: np.ndarray, best: tuple[int, int], score: float, window: tuple[int, int], area: SearchArea, width: int
) -> SearchResult:
    """The result for the float32 score map ``scores``, whose window ``best`` = (i, j) scored ``score`` (float64)."""
    i, j = best
    return SearchResult(
        x=(area.x0 + int(j)) % width,
        y=area.y0 + int(i),
        window=(int(window[0]), int(window[1])),
        score=score,
        area=area,
        image_width=width,
        scores=scores,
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


#: Model bins per block of 32 lanes (:mod:`core.search_vectors`); the last lane of block 0 counts the usable pixels.
_BINS_PER_BLOCK = LANES - 1


@njit(cache=True, nogil=True)
def _pixel_changes(lut: np.ndarray, blocks: int, like: np.ndarray) -> np.ndarray:
    """What one pixel adds to its column histogram, per bin pair: (blocks, (B + 1)²·32) of ``like``'s dtype, the 32
    lanes for r bin r and g bin B + g at row (r + 1)·(B + 1) + g + 1 (row 0, a dark pixel: nothing). It counts one in
    each lane of a model bin among the two (``lut`` (2B,): bin → compact model index, −1 if none; an r bin and a g bin
    are never the same model bin) and one in the usable lane."""
    B = lut.shape[0] // 2
    changes = np.zeros((blocks, (B + 1) ** 2 * LANES), dtype=like.dtype)
    for r in range(B):
        for g in range(B):
            row = ((r + 1) * (B + 1) + g + 1) * LANES
            changes[0, row + USABLE] = 1
            for m in (lut[r], lut[B + g]):
                if m >= 0:
                    changes[m // _BINS_PER_BLOCK, row + m % _BINS_PER_BLOCK] = 1
    return changes


@njit(cache=True, nogil=True)
def _valid_bins(bins: np.ndarray, x0: int, n_columns: int, y0: int, n_rows: int, B: int) -> bool:
    """Whether the pixels of rows y0 … y0 + n_rows − 1 and columns x0 … x0 + n_columns − 1 (mod W) of ``bins``
    (H, W, 2) int16 are what :func:`rg_bins` makes with B bins a channel: r in [0, B) and g in [B, 2B), or both
    :data:`DARK`."""
    W = bins.shape[1]
    first = min(W, x0 + n_columns)
    good = 0
    for start, stop in ((x0, first), (0, min(x0, x0 + n_columns - W))):  # the columns in at most two runs
        for row in range(y0, y0 + n_rows):
            pixels = bins[row, start:stop].reshape(-1)  # r, g, r, g, …
            for x in range(stop - start):  # no short-circuit operators, so the loop vectorises
                r, g = pixels[2 * x], pixels[2 * x + 1]
                good += ((r >= 0) & (r < B) & (g >= B) & (g < 2 * B)) | ((r == DARK) & (g == DARK))
    return bool(good == n_rows * min(n_columns, W))


#: Vectors are kept at 64-byte boundaries (in elements of at least 1 byte, 64 covers it): a 512-bit load that straddles
#: two cache lines cannot be forwarded from the store before it, which stalls the window loop's carried counts.
_ALIGN = 64


@njit(cache=True, nogil=True)
def _aligned(raw: np.ndarray, n: int) -> np.ndarray:
    """The ``n`` elements of 1-D ``raw`` (``n`` + :data:`_ALIGN` long) that start at a 64-byte boundary."""
    skip = (-raw.ctypes.data) % 64 // raw.itemsize
    return raw[skip : skip + n]


#: Window columns per strip: a strip's column histograms (~20 kB at 50-px windows) and window counts stay in the
#: 48 kB level-1 cache while its row bands are swept; the whole ring at once (190 kB) ran at level-2 speed.
_STRIP = 512


@njit(cache=True, nogil=True, error_model="numpy")
def _search_kernel(
    bins: np.ndarray,
    changes: np.ndarray,
    B: int,
    columns: np.ndarray,
    y0: int,
    q: np.ndarray,
    total: int,
    w: int,
    h: int,
    scores: np.ndarray,
) -> tuple[int, float]:
    """Fill ``scores`` (ny, nx) float32 with the scores of the area's windows (see :func:`_score`); return the flat
    index of the best (the first maximum in row-major order) and its score as float64.

    The area's pixels are ``bins`` (H, W, 2) int16 at rows y0 … y0 + ny + h − 2 and image ``columns`` (nx + w − 1,)
    (validated: :func:`_valid_bins`); ``changes`` are their :func:`_pixel_changes` for B bins a channel, whose dtype
    (int16, or int32 when w·h ≥ 2^16) is the counts'.

    The area is swept in strips of :data:`_STRIP` window columns. In a strip, per block of 32 lanes, each column has
    the histogram of its h pixels in the current row band, then one column stays zero. Per row band the column
    histograms move down a row (a pixel leaves, one enters: :func:`~core.search_vectors.move_rows`), and a window's
    counts slide right along them (a column enters, one leaves: :func:`~core.search_vectors.score_windows`). Its
    score's numerator Σ min(c_k·Q, q_k·n) is summed, for a window whose pixels are all usable, as Q·Σ min(c_k, T_k)
    + Σ_{c_k > T_k} R_k, with T_k and R_k the quotient and remainder of q_k·n by Q for that n (c_k·Q ≤ q_k·n exactly
    when c_k ≤ T_k): a vector minimum, compare and select per block; for any other window directly, in exact float64
    lanes. The divisions, as :func:`_score`'s, are done a row at a time (vectorised).
    """
    ny, nx = scores.shape
    blocks = changes.shape[0]
    strip = min(_STRIP, nx)
    stride = (strip + w) * LANES  # a block's column histograms in a strip, then the zero column
    histograms = _aligned(np.zeros(blocks * stride + _ALIGN, dtype=changes.dtype), blocks * stride)
    counts = _aligned(np.empty(blocks * strip * LANES + _ALIGN, dtype=changes.dtype), blocks * strip * LANES)
    counts = counts.reshape((blocks, strip * LANES))  # per block, the counts of each window of the strip's row
    # Per lane: q_k and, for a window whose w·h pixels are all usable (n = 2·w·h), T_k, R_k = divmod(q_k·n, Q), T
    # capped at w·h (which no count exceeds: then R = 0, never added); 0 in lanes of no model bin.
    weights = _aligned(np.zeros(blocks * LANES + _ALIGN), blocks * LANES)
    thresholds = _aligned(np.zeros(blocks * LANES + _ALIGN, dtype=changes.dtype), blocks * LANES)
    remainders = _aligned(np.zeros(blocks * LANES + _ALIGN, dtype=np.int32), blocks * LANES)
    n = 2 * np.int64(w * h)
    for m in range(q.shape[0]):
        lane = (m // _BINS_PER_BLOCK) * LANES + m % _BINS_PER_BLOCK
        weights[lane] = q[m]
        quotient = (q[m] * n) // total
        thresholds[lane] = min(quotient, w * h)
        remainders[lane] = q[m] * n - quotient * total if quotient < w * h else 0
    numerators = np.empty(strip)
    usable = np.empty(strip, dtype=np.int64)
    row_scores = np.empty(strip)
    best, best_i, best_j = -1.0, 0, 0
    for s0 in range(0, nx, strip):
        n_windows = min(strip, nx - s0)
        n_columns = n_windows + w - 1
        histograms[:] = 0
        strip_columns = columns[s0 : s0 + n_columns]
        for i in range(ny):
            for b in range(blocks):
                table = changes[b]
                if i == 0:
                    for row in range(h):
                        move_rows(histograms, b * stride, bins[y0 + row], bins[y0 + row], 0, strip_columns, table, B)
                else:
                    move_rows(histograms, b * stride, bins[y0 + i - 1], bins[y0 + i + h - 1], 1, strip_columns, table,
                               B)
            for b in range(blocks):
                lanes = slice(b * LANES, (b + 1) * LANES)
                score_windows(histograms, b * stride, w, thresholds[lanes], remainders[lanes], w * h, weights[lanes],
                              total, int(b == 0), usable, numerators[:n_windows])
            out = scores[i, s0 : s0 + n_windows]
            for j in range(n_windows):  # vectorised; as _score: the exact sum over n·Q, and 0 for no usable pixel
                denominator = np.float64(2 * usable[j]) * total
                value = numerators[j] / denominator if usable[j] > 0 else 0.0
                row_scores[j] = value
                out[j] = value
            # The row's maximum, in four chains (one would wait on each comparison); its first window only where it
            # may beat the best (ties go to the first window in row-major order, which strips visit out of order).
            top = _maximum(row_scores[:n_windows])
            if top > best or (top == best and i < best_i):  # a later strip is to the right of every earlier one
                best, best_i, best_j = top, i, s0 + int(np.argmax(row_scores[:n_windows]))
    return best_i * nx + best_j, best


@njit(cache=True, nogil=True)
def _maximum(values: np.ndarray) -> float:
    """The largest of ``values`` (n ≥ 1,) float64 (no NaN), kept in four independent chains."""
    n = values.shape[0]
    m0 = m1 = m2 = m3 = values[0]
    for j in range(0, n - 3, 4):
        m0 = max(m0, values[j])
        m1 = max(m1, values[j + 1])
        m2 = max(m2, values[j + 2])
        m3 = max(m3, values[j + 3])
    for j in range(n - n % 4, n):
        m0 = max(m0, values[j])
    return float(max(max(m0, m1), max(m2, m3)))
