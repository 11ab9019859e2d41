"""Motion blobs in the stationary camera: a moving box is recovered, on the seam too, with its own histogram."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.histogram import intersection, rg_histogram
from core.motion import MotionDetector

H, W = 120, 360
# MOG2 learns at rate 1/min(frames seen, history): after only a few frames a uniform box would be absorbed at once
WARMUP = 60


def _background(seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.integers(70, 170, (H // 10, W // 10, 3)).astype(np.uint8)
    texture = np.repeat(np.repeat(coarse, 10, axis=0), 10, axis=1)
    grey = texture.mean(axis=2, keepdims=True)
    return (0.6 * grey + 0.4 * texture).astype(np.uint8)


def _person() -> np.ndarray:
    person = np.empty((60, 30, 3), np.uint8)
    person[:30] = (190, 50, 45)
    person[30:] = (40, 60, 170)
    return person


def _frames(xs: list[int], y: int = 40, seed: int = 6):
    """Background frames with sensor noise, then the person with its top-left column at each x in turn (mod W)."""
    rng = np.random.default_rng(seed)
    background = _background()
    person = _person()
    for x in xs:
        frame = np.clip(background + rng.normal(0, 2, background.shape), 0, 255).astype(np.uint8)
        if x is not None:
            frame[y : y + 60][:, np.arange(x, x + 30) % W] = person
        yield frame


SCALES = pytest.mark.parametrize("scale", [1, 2])


@SCALES
def test_no_motion_no_blob(scale: int) -> None:
    detector = MotionDetector(scale=scale)
    assert all(detector.step(frame) is None for frame in _frames([None] * WARMUP))


@SCALES
@pytest.mark.parametrize("crop", [0, 1])
def test_moving_box_is_recovered(scale: int, crop: int) -> None:
    """Also on frames whose sides are no multiple of the scale (``crop`` px off the bottom and the right)."""
    detector = MotionDetector(scale=scale)
    xs = [None] * WARMUP + list(range(100, 140, 4))
    blobs = [detector.step(np.ascontiguousarray(frame[: H - crop, : W - crop])) for frame in _frames(xs)]
    assert all(blob is None for blob in blobs[:WARMUP])
    last = blobs[-1]
    assert last is not None
    x, y, w, h = last.bbox
    assert abs(x - xs[-1]) <= 3 and abs(y - 40) <= 3 and abs(w - 30) <= 4 and abs(h - 60) <= 4
    assert last.centroid[0] == pytest.approx(xs[-1] + 14.5, abs=2)
    # the model is the person's colours, not the box's background
    person_hist = rg_histogram(_person())
    assert intersection(last.histogram, person_hist) > 0.9
    # the model is the blob's pixels, or at scale 2 its core one pixel in from the blown-up (2-px-stepped) edge
    core = cv2.erode(last.mask.view(np.uint8), np.ones((3, 3), np.uint8)).sum() if scale == 2 else last.area
    assert last.counts.sum() == 2 * core
    assert last.mask.shape == (H - crop, W - crop) and last.mask.sum() == last.area
    rows, columns = np.nonzero(last.mask)
    assert (x, y, w, h) == (columns.min(), rows.min(), np.ptp(columns) + 1, np.ptp(rows) + 1)
    assert last.centroid == pytest.approx((columns.mean(), rows.mean()))


@SCALES
def test_box_on_the_seam_is_one_blob(scale: int) -> None:
    detector = MotionDetector(scale=scale)
    xs = [None] * WARMUP + list(range(330, 346, 4))  # the last one spans columns 342 … 11
    blob = [detector.step(frame) for frame in _frames(xs)][-1]
    assert blob is not None
    x, _, w, _ = blob.bbox
    assert abs(x - 342) <= 3 and abs(w - 30) <= 4 and x + w > W
    assert (blob.centroid[0] - (342 + 14.5) % W + W / 2) % W - W / 2 == pytest.approx(0.0, abs=2)
    assert blob.mask[:, (x + np.arange(w)) % W].sum() == blob.area == blob.mask.sum()
    assert intersection(blob.histogram, rg_histogram(_person())) > 0.9


@SCALES
def test_global_change_is_not_a_blob(scale: int) -> None:
    detector = MotionDetector(scale=scale)
    for frame in _frames([None] * WARMUP):
        detector.step(frame)
    assert detector.step(np.full((H, W, 3), 250, np.uint8)) is None  # the lights came on
