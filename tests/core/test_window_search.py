"""Windowed intersection search: the fast kernel equals the naive reference exactly, across the seam too."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import signatures_beyond_warmup

from core.histogram import RgSpec, intersection, normalise, rg_bins, rg_counts, rg_histogram
from core.window_search import SearchArea, full_area, naive_search, search, search_image, tracking_area

PALETTE = np.array(
    [(0, 0, 0), (10, 12, 8), (200, 40, 40), (40, 180, 60), (50, 60, 190), (128, 128, 128), (220, 200, 30)],
    dtype=np.uint8,
)


@st.composite
def scenes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """A small palette image (dark pixels included), a model histogram (integer or float) and a window size."""
    H = draw(st.integers(2, 14))
    W = draw(st.integers(2, 24))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    image = PALETTE[rng.integers(0, len(PALETTE), (H, W))]
    image = np.clip(image.astype(int) + rng.integers(-20, 21, image.shape), 0, 255).astype(np.uint8)
    w = draw(st.integers(1, W))
    h = draw(st.integers(1, H))
    # up to 128 bins: models of more than 31 non-zero bins take more than one block of vector lanes
    spec = RgSpec(bins=draw(st.sampled_from([4, 8, 16, 32, 64])), dark_threshold=48)
    if draw(st.booleans()):
        model = rg_counts(image[: max(1, H // 2), : max(1, W // 3)], spec=spec)
        if model.sum() == 0:
            model[spec.bins // 2] = 1
    else:
        density = draw(st.sampled_from([0.4, 1.0]))
        model = rng.random(spec.n_bins) * (rng.random(spec.n_bins) < density)
        model[0] += 0.01
    return rg_bins(image, spec), model, (w, h)


@settings(max_examples=80, deadline=None)
@given(scene=scenes())
def test_full_search_equals_naive_exactly(scene: tuple[np.ndarray, np.ndarray, tuple[int, int]]) -> None:
    bins, model, window = scene
    fast = search(bins, model, window)
    slow = naive_search(bins, model, window)
    H, W = bins.shape[:2]
    assert fast.scores.shape == (H - window[1] + 1, W) and fast.scores.dtype == np.float32
    assert np.array_equal(fast.scores, slow.scores)
    assert (fast.x, fast.y, fast.score) == (slow.x, slow.y, slow.score)


@settings(max_examples=80, deadline=None)
@given(
    scene=scenes(),
    last=st.tuples(st.integers(0, 40), st.integers(0, 20)),
    size=st.tuples(st.integers(1, 30), st.integers(1, 20)),
)
def test_tracking_search_equals_naive_exactly(
    scene: tuple[np.ndarray, np.ndarray, tuple[int, int]], last: tuple[int, int], size: tuple[int, int]
) -> None:
    bins, model, window = scene
    H, W = bins.shape[:2]
    area = tracking_area(W, H, (last[0] % W, min(last[1], H - window[1])), window, size)
    fast = search(bins, model, window, area)
    slow = naive_search(bins, model, window, area)
    assert fast.scores.shape == (area.ny, area.nx)
    assert np.array_equal(fast.scores, slow.scores)
    assert (fast.x, fast.y, fast.score) == (slow.x, slow.y, slow.score)
    # and the tracking map is the full map's restriction to the area
    full = search(bins, model, window).scores
    columns = (area.x0 + np.arange(area.nx)) % W
    assert np.array_equal(fast.scores, full[area.y0 : area.y0 + area.ny][:, columns])


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    shape=st.tuples(st.integers(2, 14), st.integers(2, 30)),
    last=st.tuples(st.integers(0, 60), st.integers(0, 20)),
    size=st.tuples(st.integers(1, 40), st.integers(1, 20)),
    full=st.booleans(),
)
def test_search_image_bins_only_the_area_and_equals_search(
    seed: int, shape: tuple[int, int], last: tuple[int, int], size: tuple[int, int], full: bool
) -> None:
    H, W = shape
    rng = np.random.default_rng(seed)
    image = PALETTE[rng.integers(0, len(PALETTE), (H, W))]
    image = np.clip(image.astype(int) + rng.integers(-20, 21, image.shape), 0, 255).astype(np.uint8)
    spec = RgSpec(bins=8)
    window = (int(rng.integers(1, W + 1)), int(rng.integers(1, H + 1)))
    model = rg_counts(image[: max(1, H // 2), : max(1, W // 3)], spec=spec)
    model[spec.bins // 2] += 1
    area = None if full else tracking_area(W, H, (last[0] % W, min(last[1], H - window[1])), window, size)
    expected = search(rg_bins(image, spec), model, window, area)
    found = search_image(image, model, window, area, spec)
    assert np.array_equal(found.scores, expected.scores)
    assert (found.x, found.y, found.score, found.area, found.image_width) == (
        expected.x, expected.y, expected.score, expected.area, expected.image_width
    )
    assert found.scores.shape == (found.area.ny, found.area.nx)


def test_search_image_refuses_an_area_off_the_image() -> None:
    image = np.full((20, 40, 3), 120, np.uint8)
    model = rg_counts(image)
    with pytest.raises(ValueError, match="does not fit"):
        search_image(image, model, (5, 5), SearchArea(0, 10, 4, 8))
    with pytest.raises(ValueError, match="does not fit"):
        search_image(image, model, (5, 5), SearchArea(45, 0, 4, 4))
    with pytest.raises(ValueError, match="does not fit"):
        search_image(image, model, (50, 5))


def _scene(width: int = 360, height: int = 120, seed: int = 4) -> np.ndarray:
    """A textured, low-saturation background (walls, furniture) of the given size, (H, W, 3) uint8 RGB."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(70, 170, (height // 10 + 1, width // 10 + 1, 3)).astype(np.uint8)
    texture = np.repeat(np.repeat(coarse, 10, axis=0), 10, axis=1)[:height, :width]
    grey = texture.mean(axis=2, keepdims=True)
    return np.clip(0.6 * grey + 0.4 * texture + rng.normal(0, 4, texture.shape), 0, 255).astype(np.uint8)


def _person(height: int = 60, width: int = 40) -> np.ndarray:
    """A two-colour "person": red shirt over blue trousers."""
    person = np.empty((height, width, 3), np.uint8)
    person[: height // 2] = (190, 50, 45)
    person[height // 2 :] = (40, 60, 170)
    return person


def test_person_found_across_the_seam() -> None:
    image = _scene()
    person = _person()
    columns = np.arange(345, 385) % 360  # 15 px left of the seam, 25 px right of it
    image[40:100][:, columns] = person
    model = rg_counts(person)
    found = search(rg_bins(image), model, (30, 50))
    assert found.x + 30 > 360  # the best window straddles the seam
    # the person's centre column is (345 + 39/2) mod 360 = 4.5; a 30-px window fits anywhere within ±5 px of it
    offset = (found.centre_column - 4.5 + 180) % 360 - 180
    assert abs(offset) <= 5
    assert found.score > 0.9
    around = tracking_area(360, 120, (found.x, found.y), (30, 50), (90, 70))
    assert around.x0 + around.nx > 360  # this area straddles the seam as well
    bins = rg_bins(image)
    fast, slow = (method(bins, model, (30, 50), around) for method in (search, naive_search))
    assert np.array_equal(fast.scores, slow.scores)


def test_darkened_target_matches_at_the_same_place() -> None:
    person = _person()
    model = rg_histogram(person)
    image = _scene()
    image[30:90, 200:240] = person
    dark = _scene()
    dark[30:90, 200:240] = (person * 0.75).round().astype(np.uint8)
    bright_found = search(rg_bins(image), model, (40, 50))
    dark_found = search(rg_bins(dark), model, (40, 50))
    assert (dark_found.x, dark_found.y) == (bright_found.x, bright_found.y)
    assert dark_found.score == pytest.approx(bright_found.score, abs=0.05)


def test_float_and_integer_models_agree_on_the_best_window() -> None:
    image = _scene()
    image[30:90, 100:140] = _person()
    bins = rg_bins(image)
    counts = rg_counts(_person())
    by_counts = search(bins, counts, (50, 50))
    by_mass = search(bins, normalise(counts), (50, 50))
    assert (by_counts.x, by_counts.y) == (by_mass.x, by_mass.y)
    assert by_counts.score == pytest.approx(by_mass.score, abs=1e-6)
    # a window's score is the Swain & Ballard intersection of unit-mass histograms
    columns = (by_counts.x + np.arange(50)) % 360
    window_hist = rg_histogram(image[by_counts.y : by_counts.y + 50][:, columns])
    assert by_counts.score == pytest.approx(intersection(window_hist, normalise(counts)), abs=1e-12)


def test_tracking_area_geometry() -> None:
    area = tracking_area(1440, 360, (700, 150), (50, 50), (200, 150))
    assert (area.nx, area.ny) == (151, 101)
    assert (area.x0, area.y0) == (625, 100)  # last window in the middle of the area
    assert area.pixel_rect((50, 50), 1440) == (625, 100, 200, 150)
    # wraps across the seam, and is shifted (not shrunk) at the top and bottom
    assert tracking_area(1440, 360, (10, 0), (50, 50)).x0 == 1440 - 65
    assert tracking_area(1440, 360, (10, 0), (50, 50)).y0 == 0
    assert tracking_area(1440, 360, (10, 310), (50, 50)).y0 == 310 - 100
    # larger than the image: the whole image
    assert tracking_area(100, 60, (5, 5), (50, 50), (500, 500)) == full_area(100, 60, (50, 50))


def test_windows_of_2_16_pixels_or_more_count_in_32_bit_lanes_exactly() -> None:
    """A 256×256 window (65 536 pixels, too many for 16-bit lanes) across the seam, dark pixels included."""
    rng = np.random.default_rng(3)
    image = PALETTE[rng.integers(0, len(PALETTE), (262, 300))]
    image = np.clip(image.astype(int) + rng.integers(-20, 21, image.shape), 0, 255).astype(np.uint8)
    bins = rg_bins(image)
    model = rg_counts(image[:40, :60])
    area = SearchArea(280, 2, 40, 5)
    fast, slow = (method(bins, model, (256, 256), area) for method in (search, naive_search))
    assert np.array_equal(fast.scores, slow.scores)
    assert (fast.x, fast.y, fast.score) == (slow.x, slow.y, slow.score)
    assert 0.0 < fast.score < 1.0


def test_ties_go_to_the_first_window_in_row_major_order_across_strips() -> None:
    """The kernel sweeps strips of 512 window columns; two equal best windows, the later strip's in an earlier row."""
    image = _scene(1200, 120)
    person = _person(40, 30)
    image[60:100, 100:130] = person  # strip 0, window row 60
    image[10:50, 800:830] = person  # strip 1, window row 10: first in row-major order
    found = search(rg_bins(image), rg_counts(person), (30, 40))
    assert (found.x, found.y) == (800, 10) and found.score == 1.0
    uniform = search(rg_bins(np.full((60, 1200, 3), 120, np.uint8)), rg_counts(person), (30, 40))
    assert (uniform.x, uniform.y) == (0, 0) and np.all(uniform.scores == uniform.scores[0, 0])


def test_a_model_of_more_than_2_24_counts_is_quantised_and_still_exact() -> None:
    image = _scene(120, 60)
    bins = rg_bins(image)
    counts = rg_counts(image[10:40, 20:60]) * (1 << 20)  # ~2^31 counts
    fast, slow = (method(bins, counts, (20, 20)) for method in (search, naive_search))
    assert np.array_equal(fast.scores, slow.scores)
    by_mass = search(bins, normalise(counts), (20, 20))
    assert np.allclose(fast.scores, by_mass.scores, atol=1e-6)


@pytest.mark.parametrize(
    "corrupt",
    [
        lambda b: b.__setitem__((3, 4, 0), 20),  # an r bin beyond the model
        lambda b: b.__setitem__((3, 4, 0), 17),  # an r bin among the g bins
        lambda b: b.__setitem__((3, 4, 1), 3),  # a g bin among the r bins
        lambda b: b.__setitem__((3, 4, 1), -1),  # dark in the g plane only
        lambda b: b.__setitem__((3, 4, 0), -7),  # below DARK
    ],
)
def test_a_corrupt_bin_image_is_refused(corrupt: Callable[[np.ndarray], None]) -> None:
    bins = rg_bins(_scene(60, 40))
    corrupt(bins)
    model = rg_counts(_person())
    with pytest.raises(ValueError, match="bin"):
        search(bins, model, (10, 10))
    # outside the area it is not read
    assert search(bins, model, (10, 10), SearchArea(20, 10, 10, 5)).scores.shape == (5, 10)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_a_model_with_nan_inf_or_negative_mass_is_refused(bad: float) -> None:
    model = rg_counts(_person()).astype(np.float64)
    model[3] = bad
    with pytest.raises(ValueError, match="model histogram"):
        search(rg_bins(_scene(60, 40)), model, (10, 10))


def test_bad_arguments_are_rejected() -> None:
    bins = rg_bins(_scene(60, 40))
    model = rg_counts(_person())
    with pytest.raises(ValueError):
        search(bins, model, (61, 10))
    with pytest.raises(ValueError):
        search(bins, np.zeros(32), (10, 10))
    with pytest.raises(ValueError):
        search(bins, model[:8], (10, 10))
    with pytest.raises(ValueError):
        search(bins, model, (10, 10), SearchArea(0, 30, 5, 5))


def test_warmup_compiles_what_a_real_search_uses() -> None:
    """After ``warmup`` on its tiny image, searches of a full-size panorama (count and float models, the whole ring
    and a tracking area) compile nothing more."""
    warm, new = signatures_beyond_warmup("from core.window_search import warmup\nwarmup()", """
from collections.abc import Callable

import numpy as np
from core.histogram import RgSpec, rg_bins, rg_counts, rg_histogram
from core.window_search import search, tracking_area
image = np.random.default_rng(0).integers(0, 256, (180, 720, 3), dtype=np.uint8)
bins = rg_bins(image, RgSpec())
search(bins, rg_counts(image[60:110, 300:350]), (50, 50))
search(bins, rg_histogram(image[60:140, 300:340]), (40, 80), tracking_area(720, 180, (300, 60), (40, 80)))
""")
    assert warm > 0 and new == {}


def test_exact_at_the_cameras_size_across_the_seam() -> None:
    """At 1440×360 with 50×50 windows: a 200×150 tracking area across the seam, searched from the binned frame and
    from the frame itself, and two window rows of the whole ring, equal the naive count score for score."""
    rng = np.random.default_rng(11)
    image = _scene(1440, 360, seed=5)
    person = np.clip(_person(80, 40).astype(int) + rng.integers(-12, 13, (80, 40, 3)), 0, 255).astype(np.uint8)
    columns = np.arange(1425, 1465) % 1440
    image[120:200][:, columns] = person
    bins, model = rg_bins(image), rg_counts(person)
    area = tracking_area(1440, 360, (1415, 120), (50, 50), (200, 150))
    assert area.x0 + area.nx > 1440  # the area straddles the seam
    slow = naive_search(bins, model, (50, 50), area)
    for fast in (search(bins, model, (50, 50), area), search_image(image, model, (50, 50), area)):
        assert np.array_equal(fast.scores, slow.scores)
        assert (fast.x, fast.y, fast.score) == (slow.x, slow.y, slow.score)
    assert slow.score > 0.7
    ring = search(bins, model, (50, 50))
    band = SearchArea(0, 119, 1440, 2)
    assert np.array_equal(ring.scores[119:121], naive_search(bins, model, (50, 50), band).scores)


def test_exact_at_the_cameras_size_with_dark_pixels_scattered() -> None:
    """Windows whose pixels are not all usable are summed another way (directly, in exact float64): 1 % of the pixels
    dark, so most windows have some; two window rows of the ring and a tracking area across the seam."""
    rng = np.random.default_rng(12)
    image = _scene(1440, 360, seed=6)
    image[140:200][:, np.arange(1420, 1460) % 1440] = _person()
    image[rng.random((360, 1440)) < 0.01] = 4
    bins, model = rg_bins(image), rg_counts(_person())
    ring = search(bins, model, (50, 50))
    band = SearchArea(0, 139, 1440, 2)
    assert np.array_equal(ring.scores[139:141], naive_search(bins, model, (50, 50), band).scores)
    area = tracking_area(1440, 360, (1410, 140), (50, 50), (200, 150))
    fast, slow = (method(bins, model, (50, 50), area) for method in (search, naive_search))
    assert np.array_equal(fast.scores, slow.scores)
    assert (fast.x, fast.y, fast.score) == (slow.x, slow.y, slow.score) and slow.score > 0.7
