"""Motion detection in the stationary camera: the most significant moving blob and its rg model histogram.

Background subtraction is OpenCV's MOG2, whose model is state held in the :class:`MotionDetector` object (no
threads, no clock: one :meth:`MotionDetector.step` per frame). Shadow pixels (MOG2 marks them 127) are not motion.
The foreground mask is opened (noise) and closed (holes) with the panorama wrapped horizontally, and its components
are labelled with the seam moved to an empty column, so a person standing on the 360° seam is one blob.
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
    foreground pixels only, ``histogram`` the same at unit mass (the model for the window search). ``mask`` (H, W)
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
    the history) are MOG2's. ``kernel`` (px, odd) is the size of the elliptical open/close element. A blob needs at
    least ``min_area`` foreground pixels; one covering more than ``max_area_fraction`` of the image is a global change
    (the first frames, a light switched on), not a person, and is ignored. ``spec`` bins the model histogram.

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
    ) -> None:
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"motion kernel must be a positive odd size, got {kernel}")
        self._subtractor = cv2.createBackgroundSubtractorMOG2(
            history=history, varThreshold=var_threshold, detectShadows=True
        )
        self._learning_rate = learning_rate
        self._element = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel, kernel))
        self._pad = kernel  # enough wrap-around context for open followed by close
        self._min_area = min_area
        self._max_area_fraction = max_area_fraction
        self._spec = spec

    @property
    def spec(self) -> RgSpec:
        """How the model histograms of blobs are binned."""
        return self._spec

    def step(self, image: np.ndarray) -> Blob | None:
        """Update the background with one (H, W, 3) uint8 RGB frame; the largest foreground blob, or None."""
        raw = self._subtractor.apply(image, learningRate=self._learning_rate)
        mask = self._clean(raw > _FOREGROUND_LEVEL)
        return self._largest_blob(image, mask)

    def _clean(self, foreground: np.ndarray) -> np.ndarray:
        """Open then close the (H, W) bool mask with the seam wrapped, so blobs on the seam are treated as whole."""
        p = self._pad
        padded = np.concatenate([foreground[:, -p:], foreground, foreground[:, :p]], axis=1).astype(np.uint8)
        padded = cv2.morphologyEx(padded, cv2.MORPH_OPEN, self._element)
        padded = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, self._element)
        return padded[:, p:-p].astype(bool)

    def _largest_blob(self, image: np.ndarray, mask: np.ndarray) -> Blob | None:
        H, W = mask.shape
        column_load = mask.sum(axis=0)
        # Roll the emptiest column to the left edge: a blob that straddles the seam is then contiguous.
        shift = int(np.argmin(column_load))
        rolled = np.roll(mask, -shift, axis=1).astype(np.uint8)
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(rolled, connectivity=8)
        if n <= 1:
            return None
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = int(stats[best, cv2.CC_STAT_AREA])
        if area < self._min_area or area > self._max_area_fraction * H * W:
            return None
        blob_mask = np.roll(labels == best, shift, axis=1)
        counts = rg_counts(image[blob_mask][None], spec=self._spec)  # the blob's pixels as a 1×n image
        fields = [cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT]
        x, y, w, h = (int(v) for v in stats[best, fields])
        cx, cy = centroids[best]
        return Blob(
            bbox=((x + shift) % W, y, w, h),
            area=area,
            centroid=(float((cx + shift) % W), float(cy)),
            counts=counts,
            histogram=normalise(counts),
            mask=blob_mask,
        )
