"""Motion detection in the stationary camera: the most significant moving blob and its rg model histogram.

Background subtraction is OpenCV's MOG2, whose model is state held in the :class:`MotionDetector` object (no
threads, no clock: one :meth:`MotionDetector.step` per frame). Shadow pixels (MOG2 marks them 127) are not motion.
The foreground mask is opened (noise) and closed (holes) with the panorama wrapped horizontally, and its components
are labelled with the seam moved to an empty column, so a person standing on the 360° seam is one blob.

MOG2, the morphology and the labelling run on the frame shrunk ``scale`` times in each direction (area averaging,
which also averages the sensor noise down); the blob's mask is then blown back up to the frame, and its histogram is
taken from the frame's own pixels. At 1440×360 and ``scale`` 2 that costs 3.2 instead of 9.7 ms CPU for MOG2 and 0.6
instead of 2.2 ms for the labelling. The box is then good to ``scale`` px, and the blown-up edge may take in up to
``scale`` − 1 px of background, so the model histogram is taken from the blob's core, the pixels at least ``scale``
− 1 px inside its edge: on the office scene that keeps the stationary heading error's p95 at 0.46° (0.58° with the
whole blob). Headings do not come from the box (the vision stage refines them on the full frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from core.histogram import DEFAULT_SPEC, RgSpec, normalise, rg_counts

#: MOG2 marks shadows 127 and foreground 255; anything above this is foreground.
_FOREGROUND_LEVEL = 200


@dataclass(frozen=True, slots=True, eq=False)
class Blob:
    """A moving region of a cylinder panorama (H, W).

    ``bbox`` = (x, y, w, h) px, x in [0, W); x + w may exceed W when the blob straddles the seam. ``area`` is its
    foreground pixel count; ``centroid`` (column, row) the mean pixel position, the column fractional in [0, W) (pass
    it to ``PanoramaCalibration.column_to_heading``). ``counts`` (2B,) int64 is the rg histogram of the blob's
    foreground pixels only (of its core at a ``scale`` above 1, see the module docstring), ``histogram`` the same at
    unit mass (the model for the window search). ``mask`` (H, W)
    bool marks the blob's pixels.
    """

    bbox: tuple[int, int, int, int]
    area: int
    centroid: tuple[float, float]
    counts: np.ndarray = field(repr=False)
    histogram: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)


class MotionDetector:
    """MOG2 background subtraction plus blob extraction for a stream of (H, W, 3) uint8 RGB cylinder panoramas.

    ``history`` (frames), ``var_threshold`` (squared Mahalanobis distance) and ``learning_rate`` (−1: automatic, from
    the history) are MOG2's. ``kernel`` (frame px, odd) is the size of the elliptical open/close element. A blob
    needs at least ``min_area`` foreground pixels of the frame; one covering more than ``max_area_fraction`` of the
    image is a global change (the first frames, a light switched on), not a person, and is ignored. ``spec`` bins the
    model histogram. ``scale`` (a positive integer) is how many times smaller the frame is for the subtraction and
    the labelling; frame sizes need not be multiples of it.

    With the automatic rate MOG2 learns at 1/min(frames seen, history), so it needs some tens of frames of background
    before a slow or uniformly coloured person stops being absorbed into it within a frame or two.
    """

    def __init__(
        self,
        *,
        history: int = 500,
        var_threshold: float = 16.0,
        learning_rate: float = -1.0,
        kernel: int = 5,
        min_area: int = 150,
        max_area_fraction: float = 0.5,
        spec: RgSpec = DEFAULT_SPEC,
        scale: int = 2,
    ) -> None:
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"motion kernel must be a positive odd size, got {kernel}")
        if scale < 1:
            raise ValueError(f"motion scale must be a positive integer, got {scale}")
        self._subtractor = cv2.createBackgroundSubtractorMOG2(
            history=history, varThreshold=var_threshold, detectShadows=True
        )
        self._learning_rate = learning_rate
        self._scale = int(scale)
        small_kernel = max(1, kernel // self._scale) | 1  # the same size in frame px, odd
        self._element = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (small_kernel, small_kernel))
        self._pad = small_kernel  # enough wrap-around context for open followed by close
        self._min_area = min_area
        self._max_area_fraction = max_area_fraction
        self._spec = spec

    @property
    def spec(self) -> RgSpec:
        """How the model histograms of blobs are binned."""
        return self._spec

    def step(self, image: np.ndarray) -> Blob | None:
        """Update the background with one (H, W, 3) uint8 RGB frame; the largest foreground blob, or None."""
        raw = self._subtractor.apply(self._shrink(image), learningRate=self._learning_rate)
        mask = self._clean(raw > _FOREGROUND_LEVEL)
        return self._largest_blob(image, mask)

    def _shrink(self, image: np.ndarray) -> np.ndarray:
        """The frame at 1/``scale`` size (each axis rounded up), by area averaging."""
        if self._scale == 1:
            return image
        H, W = image.shape[:2]
        size = (-(-W // self._scale), -(-H // self._scale))
        return cv2.resize(image, size, interpolation=cv2.INTER_AREA)

    def _clean(self, foreground: np.ndarray) -> np.ndarray:
        """Open then close the (H, W) bool mask with the seam wrapped, so blobs on the seam are treated as whole."""
        p = self._pad
        padded = np.concatenate([foreground[:, -p:], foreground, foreground[:, :p]], axis=1).astype(np.uint8)
        opened = cv2.morphologyEx(padded, cv2.MORPH_OPEN, self._element)
        closed = cv2.morphologyEx(opened, cv2.MORPH_CLOSE, self._element)
        return np.asarray(closed[:, p:-p], dtype=bool)

    def _largest_blob(self, image: np.ndarray, mask: np.ndarray) -> Blob | None:
        """The largest component of the shrunk (h, w) bool ``mask`` as a blob of the (H, W, 3) frame ``image``."""
        H, W = image.shape[:2]
        k = self._scale
        # Roll the emptiest column to the left edge: a blob that straddles the seam is then contiguous.
        shift = int(np.argmin(mask.sum(axis=0)))
        rolled = np.roll(mask, -shift, axis=1).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(rolled, connectivity=8)
        if n <= 1:
            return None
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        if stats[best, cv2.CC_STAT_AREA] > self._max_area_fraction * mask.size:
            return None
        fields = [cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT]
        x, y, w, h = (int(v) for v in stats[best, fields])
        # The frame rows and columns the blob's box covers, columns in ring order from its left edge (a frame side
        # that is no multiple of the scale cuts the last shrunk row or column short), and the blob in them.
        rows = np.arange(y * k, min((y + h) * k, H))
        columns = (((x + shift + np.arange(w)) % mask.shape[1])[:, None] * k + np.arange(k)).ravel()
        kept = columns < W
        columns = columns[kept]
        shrunk_columns = np.repeat(np.arange(w), k)[kept]
        box = (labels[y : y + h, x : x + w] == best)[(rows - y * k) // k][:, shrunk_columns]
        area = int(np.count_nonzero(box))
        if area < self._min_area:
            return None
        box_rows, box_columns = np.nonzero(box)
        left, top = int(box_columns.min()), int(box_rows.min())
        counts = rg_counts(image[np.ix_(rows, columns)][self._core(box)][None], spec=self._spec)  # pixels as 1×n
        blob_mask = np.zeros((H, W), dtype=bool)
        blob_mask[np.ix_(rows, columns)] = box
        return Blob(
            bbox=(int(columns[left]), int(rows[top]), int(box_columns.max()) - left + 1, int(box_rows.max()) - top + 1),
            area=area,
            centroid=(float((columns[left] + box_columns.mean() - left) % W), float(rows[0] + box_rows.mean())),
            counts=counts,
            histogram=normalise(counts),
            mask=blob_mask,
        )

    def _core(self, box: np.ndarray) -> np.ndarray:
        """The pixels of the grown blob ``box`` (h, w) bool at least ``scale`` − 1 px inside its edge (all of it when
        that leaves nothing: a blob only a few shrunk pixels thick)."""
        if self._scale == 1:
            return box
        side = 2 * self._scale - 1
        element = np.ones((side, side), np.uint8)
        core = cv2.erode(box.view(np.uint8), element, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        return core.view(bool) if core.any() else box
