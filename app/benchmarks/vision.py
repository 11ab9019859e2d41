"""Vision benchmarks: the simulated renderer, windowed intersection search, rg binning, motion step, donut unwarp.

Panorama 1440×360 (720×180 with ``quick``), 50×50 windows, stride 1, 16+16 bins, a 40×80 two-colour person on a
textured background. Times are CPU times (``time.process_time``, so OpenCV's worker threads count), the best of
several runs (ten times as many for the sub-millisecond tracking searches), in milliseconds, measured after
:func:`warmup`. Every figure that has an anchor comes with its ratio against it, measured in the same run: the
renderer (a moving camera, and one standing still, composed from its cached room) against its bit-identical
reference kernel (the renderer before issue 11), the motion step against the same detector on the full-size frame
(``scale=1``), the search against the naive per-window count, whose full-ring time is extrapolated from a band of
window rows (it would take tens of seconds), and a tracking search from the frame (only the area's pixels binned)
against binning the whole frame first.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import cv2
import numpy as np

from core.histogram import rg_bins, rg_counts
from core.motion import MotionDetector
from core.panorama import DonutGeometry, PanoramaCalibration, Unwarper
from core.scene import SCENES_DIR, load_scene
from core.window_search import SearchArea, full_area, naive_search, search, search_image, tracking_area, warmup
from drivers.sim import panoramic

WINDOW = (50, 50)


def _best_ms(fn: Callable[[], object], repeats: int) -> float:
    """The best CPU time (ms) of ``repeats`` calls of ``fn``."""
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best * 1e3


def _ratio(name: str, value_ms: float, anchor_ms: float, anchor: str, **extra: object) -> list[dict]:
    """A figure (ms) and its ratio to the anchor (ms) measured in the same run, as two result rows."""
    return [
        {"name": name, "value": value_ms, "unit": "ms", **extra},
        {"name": f"{name}.{anchor}", "value": anchor_ms, "unit": "ms", **extra},
        {"name": f"{name}.speedup", "value": anchor_ms / value_ms, "unit": "x", "anchor": anchor},
    ]


def _render_figures(width: int, height: int, repeats: int) -> list[dict]:
    """One frame of the paper's room seen by its stationary camera, the person in view: fast kernel vs reference."""
    scene = load_scene(SCENES_DIR / "paper_room.toml")
    calibration = PanoramaCalibration(width=width, height=height)
    cam, occupied = scene.camera, scene.obstacle_mask()
    times = {}
    yaws = iter(np.linspace(cam.yaw, cam.yaw + 1.0, repeats + 3))  # a moving camera: a new pose every frame
    for label, shade, yaw in (
        ("fast", panoramic._compose, lambda: float(next(yaws))),
        ("still", panoramic._compose, lambda: cam.yaw),
        ("reference", panoramic._compose_reference, lambda: cam.yaw),
    ):
        renderer = panoramic.PanoramaRenderer(scene, calibration, shade=shade)

        def frame(renderer: panoramic.PanoramaRenderer = renderer, yaw: Callable[[], float] = yaw) -> None:
            renderer.render(cam.position, yaw(), cam.height, scene.subject.waypoints[0], 1.0, occupied,
                            np.random.default_rng(0))

        for _ in range(3):  # compiles the reference kernel (the warm-up leaves it out); a still camera caches its room
            frame()
        times[label] = _best_ms(frame, repeats)
    size = {"width": width, "height": height}
    return _ratio("vision.render", times["fast"], times["reference"], "reference", **size) + _ratio(
        "vision.render.still", times["still"], times["reference"], "reference", note="camera standing still", **size
    )


def _panorama(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A textured panorama (H, W, 3) uint8 RGB with a noisy two-colour person, and the person's pixels."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(60, 190, (height // 8 + 1, width // 8 + 1, 3)).astype(np.uint8)
    image = np.repeat(np.repeat(coarse, 8, axis=0), 8, axis=1)[:height, :width].copy()
    person = np.empty((80, 40, 3), np.uint8)
    person[:40] = (190, 50, 45)
    person[40:] = (40, 60, 170)
    person = np.clip(person + rng.normal(0, 12, person.shape), 0, 255).astype(np.uint8)  # cloth texture: more bins
    image[height // 3 : height // 3 + 80, width // 2 : width // 2 + 40] = person
    return image, person


def _calchist_search(bins: np.ndarray, model: np.ndarray, area: SearchArea) -> np.ndarray:
    """The per-window ``cv2.calcHist`` baseline of ``reference/vision_notes.md`` (float scores; no seam handling)."""
    n_bins = model.shape[0]
    shifted = (bins + 1).astype(np.uint8)  # dark pixels (−1) become bin 0, which is dropped
    model_mass = model / model.sum()
    scores = np.empty((area.ny, area.nx), np.float32)
    w, h = WINDOW
    for i in range(area.ny):
        for j in range(area.nx):
            patch = shifted[area.y0 + i : area.y0 + i + h, area.x0 + j : area.x0 + j + w]
            counts = cv2.calcHist([patch], [0, 1], None, [n_bins + 1, n_bins + 1], [0, n_bins + 1, 0, n_bins + 1])
            hist = (counts.sum(axis=1) + counts.sum(axis=0))[1:]
            total = hist.sum()
            scores[i, j] = np.minimum(hist / total, model_mass).sum() if total else 0.0
    return scores


def run(quick: bool = False) -> list[dict]:
    """The vision figures: a list of {name, value, unit, …} dicts (see :mod:`app.benchmarks`)."""
    width, height = (720, 180) if quick else (1440, 360)
    repeats = 3 if quick else 10
    warmup()
    panoramic.warmup()
    image, person = _panorama(width, height)
    size = {"width": width, "height": height, "window": f"{WINDOW[0]}x{WINDOW[1]}"}
    results = _render_figures(width, height, repeats)

    bins_ms = _best_ms(lambda: rg_bins(image), repeats)
    results.append({"name": "vision.rg_bins", "value": bins_ms, "unit": "ms", **size})

    bins = rg_bins(image)
    model = rg_counts(person)
    found = search(bins, model, WINDOW)
    tracking = tracking_area(width, height, (found.x, found.y), WINDOW, (200, 150))
    full = full_area(width, height, WINDOW)
    fast_ms: dict[str, float] = {}
    for label, area in (("full", full), ("tracking", tracking)):
        # a sub-millisecond call takes more tries for its best time to be its cost on a loaded machine
        tries = repeats * (10 if label == "tracking" else 1)
        fast_ms[label] = _best_ms(partial(search, bins, model, WINDOW, area), tries)
        # the naive method on a band of window rows, scaled to the whole area
        band_rows = min(area.ny, 2 if label == "full" else (10 if quick else area.ny))
        band = SearchArea(area.x0, area.y0, area.nx, band_rows)
        naive_ms = _best_ms(partial(naive_search, bins, model, WINDOW, band), 1) * area.ny / band_rows
        windows = area.nx * area.ny
        results += [
            {"name": f"vision.search.{label}", "value": fast_ms[label], "unit": "ms", "windows": windows, **size},
            {
                "name": f"vision.search.{label}.naive",
                "value": naive_ms,
                "unit": "ms",
                "windows": windows,
                "extrapolated_from_rows": band_rows if band_rows < area.ny else None,
                **size,
            },
            {"name": f"vision.search.{label}.speedup", "value": naive_ms / fast_ms[label], "unit": "x", **size},
        ]

    # What a tracking step costs from the frame: the area's pixels binned alone (search_image), against binning the
    # whole frame first (the search before issue 11's binning change); the same result.
    from_frame_ms = _best_ms(partial(search_image, image, model, WINDOW, tracking), repeats * 10)
    whole_ms = _best_ms(lambda: search(rg_bins(image), model, WINDOW, tracking), repeats * 10)
    results += _ratio("vision.search.tracking.from_frame", from_frame_ms, whole_ms, "whole_frame_binned", **size)

    calchist_ms = _best_ms(lambda: _calchist_search(bins, model, tracking), 1)
    results += [
        {"name": "vision.search.tracking.calchist", "value": calchist_ms, "unit": "ms", **size},
        {"name": "vision.search.tracking.calchist_speedup", "value": calchist_ms / fast_ms["tracking"], "unit": "x"},
    ]

    rng = np.random.default_rng(1)
    frames = [np.clip(image + rng.normal(0, 2, image.shape), 0, 255).astype(np.uint8) for _ in range(4)]
    motion_ms = {}
    for scale in (2, 1):
        detector = MotionDetector(scale=scale)
        for frame in frames:
            detector.step(frame)
        motion_ms[scale] = _best_ms(partial(detector.step, frames[0]), repeats)
    results += _ratio(
        "vision.motion.step", motion_ms[2], motion_ms[1], "full_size", note="MOG2+morphology+blobs at 1/2 size", **size
    )

    side = 2 * height + 80
    centre = side / 2
    donut = DonutGeometry(image_width=side, image_height=side, cx=centre, cy=centre, r_inner=40.0, r_outer=centre - 1)
    unwarp = Unwarper.build(PanoramaCalibration(width=width, height=height, donut=donut))
    raw = np.random.default_rng(2).integers(0, 256, (side, side, 3), dtype=np.uint8)
    unwarp_ms = _best_ms(lambda: unwarp(raw), repeats)
    results.append({"name": "vision.unwarp.remap", "value": unwarp_ms, "unit": "ms", "donut": f"{side}x{side}", **size})
    return results


if __name__ == "__main__":
    for row in run():
        print(row)
