"""rg histograms: binning, dark-pixel policy, unit mass, intensity invariance, Swain & Ballard intersection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.histogram import DARK, RgSpec, intersection, rg_bins, rg_bins_rect, rg_counts, rg_histogram


def test_bins_follow_chromaticity() -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    spec = RgSpec(bins=16, dark_threshold=48)
    bins = rg_bins(image, spec)
    total = image.astype(np.int64).sum(axis=2)
    usable = total >= 48
    r = np.minimum(image[..., 0].astype(np.int64) * 16 // np.maximum(total, 1), 15)
    g = np.minimum(image[..., 1].astype(np.int64) * 16 // np.maximum(total, 1), 15)
    assert np.array_equal(bins[..., 0], np.where(usable, r, DARK))
    assert np.array_equal(bins[..., 1], np.where(usable, 16 + g, DARK))
    # pure red sits in the last r bin, not past it
    assert tuple(rg_bins(np.array([[[255, 0, 0]]], np.uint8), spec)[0, 0]) == (15, 16)


def test_histogram_is_concatenated_and_unit_mass() -> None:
    spec = RgSpec(bins=8)
    image = np.full((10, 10, 3), (200, 40, 40), np.uint8)
    hist = rg_histogram(image, spec=spec)
    assert hist.shape == (16,) and hist.dtype == np.float64
    assert hist.sum() == pytest.approx(1.0)
    assert hist[0:8].sum() == pytest.approx(0.5) and hist[8:].sum() == pytest.approx(0.5)
    assert rg_counts(image, spec=spec).sum() == 200  # one r and one g count per pixel


def test_dark_pixels_are_excluded_at_the_threshold() -> None:
    spec = RgSpec(dark_threshold=60)
    colour = np.full((4, 4, 3), (150, 60, 30), np.uint8)
    with_dark = np.concatenate([colour, np.zeros((4, 4, 3), np.uint8), np.full((4, 4, 3), (19, 20, 20), np.uint8)])
    assert np.array_equal(rg_counts(with_dark, spec=spec), rg_counts(colour, spec=spec))
    # sum 59 is dark, sum 60 is not
    assert rg_counts(np.array([[[19, 20, 20]]], np.uint8), spec=spec).sum() == 0
    assert rg_counts(np.array([[[20, 20, 20]]], np.uint8), spec=spec).sum() == 2
    # an all-dark region has no histogram, and matches nothing
    black = rg_histogram(np.zeros((5, 5, 3), np.uint8), spec=spec)
    assert not black.any() and intersection(black, rg_histogram(colour, spec=spec)) == 0.0


def test_mask_selects_pixels() -> None:
    image = np.zeros((6, 6, 3), np.uint8)
    image[:3] = (200, 30, 30)
    image[3:] = (30, 30, 200)
    mask = np.zeros((6, 6), bool)
    mask[3:] = True
    assert np.array_equal(rg_counts(image, mask), rg_counts(image[3:]))


def test_darkened_target_keeps_its_histogram() -> None:
    rng = np.random.default_rng(2)
    target = np.clip(rng.normal((180, 70, 50), 12, (60, 40, 3)), 0, 255).astype(np.uint8)
    darker = (target * 0.75).round().astype(np.uint8)
    assert intersection(rg_histogram(darker), rg_histogram(target)) > 0.9
    other = np.clip(rng.normal((60, 170, 60), 12, (60, 40, 3)), 0, 255).astype(np.uint8)
    assert intersection(rg_histogram(other), rg_histogram(target)) < 0.2


def test_intersection_properties_and_opencv_agreement() -> None:
    rng = np.random.default_rng(3)
    a = rg_histogram(rng.integers(0, 256, (20, 20, 3), dtype=np.uint8))
    b = rg_histogram(rng.integers(0, 256, (30, 10, 3), dtype=np.uint8))
    assert intersection(a, a) == pytest.approx(1.0)
    assert intersection(a, b) == pytest.approx(intersection(b, a))
    assert 0.0 <= intersection(a, b) <= 1.0
    # OpenCV's HISTCMP_INTERSECT is the same Σ min; ravel both, as OpenCV 5 asserts equal shapes
    assert cv2.compareHist(a.astype(np.float32), b.astype(np.float32), cv2.HISTCMP_INTERSECT) == pytest.approx(
        intersection(a, b), abs=1e-6
    )
    with pytest.raises(ValueError):
        intersection(a, a[:-1])


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(ValueError):
        rg_bins(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError):
        rg_bins(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError):
        RgSpec(bins=0)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    shape=st.tuples(st.integers(1, 12), st.integers(1, 20)),
    rect=st.tuples(st.integers(0, 40), st.integers(0, 12), st.integers(1, 20), st.integers(1, 12)),
    bins=st.sampled_from([1, 3, 16, 128]),
)
def test_rg_bins_rect_is_the_rectangle_of_rg_bins_across_the_seam(seed, shape, rect, bins) -> None:
    H, W = shape
    image = np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)
    x, y, w, h = rect[0] % W, min(rect[1], H - 1), min(rect[2], W), rect[3]
    h = min(h, H - y)
    spec = RgSpec(bins=bins)
    columns = (x + np.arange(w)) % W
    expected = rg_bins(image, spec)[y : y + h][:, columns]
    assert np.array_equal(rg_bins_rect(image, (x, y, w, h), spec), expected)


@pytest.mark.parametrize(
    "rect", [(-1, 0, 2, 2), (10, 0, 2, 2), (0, 0, 11, 2), (0, 3, 2, 3), (0, 0, 0, 1), (0, -1, 1, 1)]
)
def test_rg_bins_rect_refuses_a_rectangle_off_the_image(rect) -> None:
    with pytest.raises(ValueError, match="does not fit"):
        rg_bins_rect(np.zeros((5, 10, 3), np.uint8), rect)
