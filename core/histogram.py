"""rg chromaticity histograms (the paper's colour feature) and Swain & Ballard intersection.

The feature is the 1-D histogram of r = R/(R+G+B) concatenated with the 1-D histogram of g = G/(R+G+B). Each
non-dark pixel adds one count to an r bin (indices 0 … B−1) and one to a g bin (indices B … 2B−1), so a region of
n usable pixels has 2n counts; histograms are compared at unit mass, which makes a 50×50 window and a blob of any size
comparable. Chromaticity is invariant to a uniform intensity scale, so a target darkened ×0.75 keeps its histogram
up to 8-bit rounding.

Images are (H, W, 3) uint8 in **RGB** order, indexed ``[row, col]``. Bins are computed in integer arithmetic
(``bin = (R·B) // (R+G+B)``) by one kernel, so every path that needs them (blob model, window search, its naive
reference) gets exactly the same bins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

#: Marks a dark pixel in a bin image: it belongs to no bin and does not count towards any histogram's mass.
DARK = -1


@dataclass(frozen=True, slots=True)
class RgSpec:
    """How pixels are binned.

    ``bins`` per channel (total 2·bins). The default 16 gives bins 1/16 wide in chromaticity: fine enough to tell
    skin, clothing and walls apart, coarse enough that 8-bit rounding and sensor noise seldom move a pixel across a
    bin edge, and small enough that the exhaustive search (cost ∝ non-zero model bins) stays cheap.

    ``dark_threshold``: pixels with R+G+B below it are excluded. Chromaticity is 0/0 at black, and near black one
    grey level moves r by 1/(R+G+B); at the default 48 that is at most 1/48 of chromaticity, a third of a bin, so a
    dark pixel cannot scatter across bins. A target darkened ×0.75 stays above it unless it was already near black.
    """

    bins: int = 16
    dark_threshold: int = 48

    def __post_init__(self) -> None:
        if not 1 <= self.bins <= 128:
            raise ValueError(f"rg bins per channel must be in 1..128, got {self.bins}")
        if not 1 <= self.dark_threshold <= 765:
            raise ValueError(f"rg dark_threshold must be in 1..765 (sum of R+G+B), got {self.dark_threshold}")

    @property
    def n_bins(self) -> int:
        """The length 2·bins of a concatenated rg histogram."""
        return 2 * self.bins


DEFAULT_SPEC = RgSpec()


@njit(cache=True, nogil=True)
def _rg_bins_kernel(image: np.ndarray, bins: int, dark_threshold: int, x0: int, y0: int, out: np.ndarray) -> None:
    """Bin the pixels of ``image`` (H, W, 3) in rows y0 … y0 + h − 1 and columns x0 … x0 + w − 1 modulo W (the ring
    wraps) into ``out`` (h, w, 2), in integer arithmetic."""
    W = image.shape[1]
    h, w = out.shape[0], out.shape[1]
    first = min(w, W - x0)  # the columns in at most two runs of the ring, so the inner loop has no wrap test
    for row in range(h):
        pixels = image[y0 + row]
        binned = out[row]
        _bin_run(pixels, binned, 0, first, x0, bins, dark_threshold)
        _bin_run(pixels, binned, first, w, x0 - W, bins, dark_threshold)


@njit(cache=True, nogil=True)
def _bin_run(
    pixels: np.ndarray, binned: np.ndarray, start: int, stop: int, offset: int, bins: int, dark_threshold: int
) -> None:
    """Bins ``binned[start:stop]`` (., 2) of the pixels ``pixels[start + offset : stop + offset]`` (., 3)."""
    for c in range(start, stop):
        r = np.int32(pixels[c + offset, 0])
        g = np.int32(pixels[c + offset, 1])
        total = r + g + np.int32(pixels[c + offset, 2])
        if total < dark_threshold:
            binned[c, 0] = DARK
            binned[c, 1] = DARK
        else:
            # r == total (pure red) would land one past the last bin
            binned[c, 0] = min(int((r * bins) // total), bins - 1)
            binned[c, 1] = bins + min(int((g * bins) // total), bins - 1)


def rg_bins(image: np.ndarray, spec: RgSpec = DEFAULT_SPEC) -> np.ndarray:
    """Per-pixel bin indices of an (H, W, 3) uint8 RGB image: (H, W, 2) int16, r bin then g bin (offset by B).

    Dark pixels (R+G+B < ``spec.dark_threshold``) are :data:`DARK` in both planes.
    """
    image = _check_rgb(image)
    return rg_bins_rect(image, (0, 0, image.shape[1], image.shape[0]), spec)


def rg_bins_rect(image: np.ndarray, rect: tuple[int, int, int, int], spec: RgSpec = DEFAULT_SPEC) -> np.ndarray:
    """:func:`rg_bins` of the pixels of ``rect`` = (x, y, w, h) px only, as (h, w, 2) int16: columns x … x+w−1
    modulo the image width (a rectangle may cross the 360° seam), rows y … y+h−1, read in place."""
    image = _check_rgb(image)
    H, W = image.shape[:2]
    x, y, w, h = (int(v) for v in rect)
    if not (0 <= x < W and 1 <= w <= W and y >= 0 and h >= 1 and y + h <= H):
        raise ValueError(f"rectangle {rect} does not fit a {W}×{H} image")
    out = np.empty((h, w, 2), dtype=np.int16)
    _rg_bins_kernel(image, spec.bins, spec.dark_threshold, x, y, out)
    return out


def counts_from_bins(bins: np.ndarray, n_bins: int, mask: np.ndarray | None = None) -> np.ndarray:
    """The (n_bins,) int64 counts of a bin image (H, W, 2) int16, optionally only where ``mask`` (H, W) is non-zero."""
    selected = bins if mask is None else bins[np.asarray(mask).astype(bool)]
    flat = selected.reshape(-1)
    return np.bincount(flat[flat != DARK], minlength=n_bins).astype(np.int64)


def rg_counts(image: np.ndarray, mask: np.ndarray | None = None, spec: RgSpec = DEFAULT_SPEC) -> np.ndarray:
    """The concatenated rg histogram of an (H, W, 3) uint8 RGB image as (2B,) int64 counts.

    ``mask`` (H, W), if given, selects the pixels (non-zero = in). The counts sum to twice the number of selected
    non-dark pixels.
    """
    return counts_from_bins(rg_bins(image, spec), spec.n_bins, mask)


def normalise(counts: np.ndarray) -> np.ndarray:
    """Counts (any shape, non-negative) scaled to unit mass, float64; all zeros stay all zeros (nothing to compare)."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    return counts / total if total > 0 else np.zeros_like(counts)


def rg_histogram(image: np.ndarray, mask: np.ndarray | None = None, spec: RgSpec = DEFAULT_SPEC) -> np.ndarray:
    """The unit-mass concatenated rg histogram (2B,) float64 of an RGB image (see :func:`rg_counts`)."""
    return normalise(rg_counts(image, mask, spec))


def intersection(image_hist: np.ndarray, model_hist: np.ndarray) -> float:
    """Swain & Ballard normalised intersection Σ min(I, M) of two unit-mass histograms of equal length, in [0, 1].

    Asymmetric in general (not a metric); with both at unit mass it is symmetric. Either at zero mass gives 0.
    """
    image_hist = np.ravel(image_hist)
    model_hist = np.ravel(model_hist)  # OpenCV 4 calcHist returns (N, 1), OpenCV 5 (N,)
    if image_hist.shape != model_hist.shape:
        raise ValueError(f"histogram lengths differ: {image_hist.shape[0]} vs {model_hist.shape[0]}")
    return float(np.minimum(image_hist, model_hist).sum())


def _check_rgb(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got shape {shape} dtype {dtype}")
    return np.ascontiguousarray(image)
