"""The simulated panoramic camera: the person where the geometry says, occlusion, light, donut output, speed."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from core.geometry import bearing
from core.histogram import intersection, rg_histogram
from core.messages import Command
from core.panorama import DonutGeometry, PanoramaCalibration, Unwarper
from core.scene import load_scene
from core.visibility import line_of_sight
from drivers.sim.panoramic import STEADY, Lighting, PanoramaRenderer, SimPanoramicCamera, _compose_reference, warmup
from drivers.sim.world import SimWorld

# The fixture room with a cabinet in the middle: a fixed occluder at known coordinates.
SCENE = load_scene(Path(__file__).resolve().parents[1] / "data" / "cabinet_room.toml")
CAL = PanoramaCalibration()


@pytest.fixture(scope="module")
def quiet() -> PanoramaRenderer:
    """A noiseless renderer in steady light, so rendering with and without the person differs only in the person."""
    warmup()
    return PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0)


def _person_columns(renderer: PanoramaRenderer, eye, yaw: float, height: float, subject) -> np.ndarray:
    """The columns (sorted indices) where the person changes the image."""
    occupied = SCENE.obstacle_mask()
    rng = np.random.default_rng(0)
    with_person = renderer.render(eye, yaw, height, subject, 0.0, occupied, rng)
    empty = renderer.render(eye, yaw, height, None, 0.0, occupied, rng)
    return np.flatnonzero(np.any(with_person != empty, axis=(0, 2)))


def _centre(columns: np.ndarray, width: int) -> float:
    """The centre of a contiguous run of columns that may wrap the seam."""
    shift = width // 2 - int(columns[0])
    moved = np.sort((columns + shift) % width)
    assert moved[-1] - moved[0] == moved.shape[0] - 1, "the person is one contiguous run of columns"
    return ((moved[0] + moved[-1]) / 2.0 - shift) % width


@pytest.mark.parametrize(
    "eye, yaw, subject",
    [
        (SCENE.camera.position, SCENE.camera.yaw, (5.4, 3.9)),
        (SCENE.camera.position, SCENE.camera.yaw, (1.2, 5.1)),
        ((4.35, 0.9), 1.5708, (5.4, 3.9)),  # the robot's start, facing +y: heading zero turns with the body
        ((4.35, 0.9), -2.5, (1.0, 1.8)),
        ((3.0, 4.5), 3.0, (1.02, 4.78)),  # along heading zero: the person straddles the 360° seam
    ],
)
def test_person_appears_at_the_column_of_its_true_bearing(quiet, eye, yaw: float, subject) -> None:
    assert line_of_sight(SCENE.obstacle_mask(), SCENE.grid, eye, subject)
    columns = _person_columns(quiet, eye, yaw, 1.0, subject)
    expected = CAL.heading_to_column(bearing(eye, subject) - yaw)
    error = abs((_centre(columns, CAL.width) - expected + CAL.width / 2) % CAL.width - CAL.width / 2)
    assert error <= 1.0
    # its angular width is that of a 0.25 m radius cylinder at that range (within a column each side)
    width = 2 * math.asin(SCENE.subject.radius / math.dist(eye, subject)) / CAL.rad_per_column
    assert abs(columns.size - width) <= 2.5


def test_person_is_taller_when_near_and_stands_on_the_floor(quiet) -> None:
    """Perspective height: rows span the person's angular height from the camera height."""
    eye = SCENE.camera.position
    occupied = SCENE.obstacle_mask()
    rows = {}
    for distance in (2.5, 5.0):
        subject = (eye[0] + distance * math.cos(1.0), eye[1] + distance * math.sin(1.0))
        a = quiet.render(eye, 0.0, SCENE.camera.height, subject, 0.0, occupied, np.random.default_rng(0))
        b = quiet.render(eye, 0.0, SCENE.camera.height, None, 0.0, occupied, np.random.default_rng(0))
        changed = np.flatnonzero(np.any(a != b, axis=(1, 2)))
        rows[distance] = (changed.min(), changed.max())
        # the feet at z = 0 and the head top at z = height, on the cylinder v = v_h - f (z - h_cam) / d, with d the
        # range of the body's near side
        focal = CAL.width / (2 * math.pi)
        horizon = 0.45 * CAL.height
        near = distance - SCENE.subject.radius
        top = horizon - focal * (SCENE.subject.height - SCENE.camera.height) / near
        bottom = horizon + focal * SCENE.camera.height / near
        assert abs(changed.min() - top) <= 2 and abs(changed.max() - bottom) <= 2
    assert rows[2.5][1] - rows[2.5][0] > 1.9 * (rows[5.0][1] - rows[5.0][0])


def test_person_behind_an_obstacle_is_hidden_and_in_front_is_seen(quiet) -> None:
    eye = SCENE.camera.position
    occupied = SCENE.obstacle_mask()
    hidden = (3.15, 4.3)  # straight behind the cabinet [2.7, 3.6] x [2.7, 3.3] from the camera at (2.4, 0.9)
    assert not line_of_sight(occupied, SCENE.grid, eye, hidden)
    assert _person_columns(quiet, eye, 0.0, SCENE.camera.height, hidden).size == 0
    in_front = (3.1, 2.2)
    assert _person_columns(quiet, eye, 0.0, SCENE.camera.height, in_front).size > 0
    # half behind the cabinet's edge: only the part beyond the edge shows
    edge = (2.89, 4.87)  # on the bearing of the cabinet's corner (2.7, 3.3)
    seen = _person_columns(quiet, eye, 0.0, SCENE.camera.height, edge)
    full = 2 * math.asin(SCENE.subject.radius / math.dist(eye, edge)) / CAL.rad_per_column
    assert 0 < seen.size < 0.9 * full


def test_edited_map_cells_occlude() -> None:
    renderer = PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0)
    eye, subject = SCENE.camera.position, (2.4, 4.5)
    occupied = SCENE.obstacle_mask()
    rng = np.random.default_rng(0)
    before = renderer.render(eye, 0.0, 1.2, subject, 0.0, occupied, rng)
    walled = occupied.copy()
    walled[9, 6:10] = True  # a wall across the line of sight, drawn by the operator
    after = renderer.render(eye, 0.0, 1.2, subject, 0.0, walled, rng)
    column = int(round(CAL.heading_to_column(bearing(eye, subject))))
    assert not np.array_equal(before[:, column], after[:, column])
    assert np.array_equal(after, renderer.render(eye, 0.0, 1.2, None, 0.0, walled, rng))


def test_light_changes_brightness_not_chromaticity() -> None:
    lighting = Lighting(gain_min=0.6, gain_max=1.2, period=40.0)
    assert lighting.gain(10.0) == pytest.approx(1.2) and lighting.gain(30.0) == pytest.approx(0.6)
    renderer = PanoramaRenderer(SCENE, CAL, lighting=lighting, noise_sigma=3.0)
    eye, subject = SCENE.camera.position, (5.4, 3.9)
    occupied = SCENE.obstacle_mask()
    bright = renderer.render(eye, 0.0, 1.2, subject, 10.0, occupied, np.random.default_rng(1))
    dim = renderer.render(eye, 0.0, 1.2, subject, 30.0, occupied, np.random.default_rng(2))
    ratio = bright.mean() / dim.mean()
    assert 1.8 < ratio < 2.05  # 1.2 / 0.6, less a little saturation of the brightest surfaces
    assert intersection(rg_histogram(bright), rg_histogram(dim)) > 0.9
    columns = _person_columns(PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0), eye, 0.0, 1.2, subject)
    person = np.s_[100:260, columns[2] : columns[-2]]
    assert intersection(rg_histogram(bright[person]), rg_histogram(dim[person])) > 0.85


def test_moving_gradient_is_multiplicative_and_moves() -> None:
    lighting = Lighting(gain_min=1.0, gain_max=1.0, gradient=0.3, gradient_period=40.0)
    renderer = PanoramaRenderer(SCENE, CAL, lighting=lighting, noise_sigma=0.0)
    eye = SCENE.camera.position
    occupied = SCENE.obstacle_mask()
    rng = np.random.default_rng(0)
    a = renderer.render(eye, 0.0, 1.2, None, 0.0, occupied, rng).astype(float)
    b = renderer.render(eye, 0.0, 1.2, None, 20.0, occupied, rng).astype(float)  # the ramp has turned by π
    steady = PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0)
    flat = steady.render(eye, 0.0, 1.2, None, 0.0, occupied, rng)
    column_gain = (a / np.maximum(flat, 1)).mean(axis=(0, 2))
    assert column_gain.max() - column_gain.min() > 0.2  # a gradient round the room
    assert np.corrcoef((a - b).mean(axis=(0, 2)), column_gain)[0, 1] > 0.9  # and it has moved
    assert intersection(rg_histogram(a.astype(np.uint8)), rg_histogram(flat)) > 0.9


def test_donut_output_unwarps_to_the_cylinder() -> None:
    donut = DonutGeometry(image_width=900, image_height=900, cx=449.5, cy=449.5, r_inner=235.0, r_outer=445.0)
    donut_cal = PanoramaCalibration(donut=donut)
    assert donut_cal.source_shape == (900, 900, 3)
    eye, subject = SCENE.camera.position, (5.4, 3.9)
    occupied = SCENE.obstacle_mask()
    cylinder = PanoramaRenderer(SCENE, CAL, noise_sigma=0.0).render(eye, 0.0, 1.2, subject, 3.0, occupied,
                                                                   np.random.default_rng(0))
    raw = PanoramaRenderer(SCENE, donut_cal, noise_sigma=0.0).render(eye, 0.0, 1.2, subject, 3.0, occupied,
                                                                    np.random.default_rng(0))
    assert raw.shape == donut_cal.source_shape and raw[0, 0].tolist() == [0, 0, 0]  # off the ring is black
    unwarped = Unwarper.build(donut_cal)(raw)
    difference = np.abs(unwarped.astype(int) - cylinder.astype(int))
    assert difference.mean() < 6.0  # two bilinear resamplings of a textured image
    # the person's colour lands in the same columns: red shirt pixels' mean column agrees to a fraction of a pixel
    def shirt_column(image: np.ndarray) -> float:
        red = (image[..., 0] > 120) & (image[..., 1] < 70) & (image[..., 2] < 70)
        return float(np.nonzero(red)[1].mean())

    assert shirt_column(unwarped) == pytest.approx(shirt_column(cylinder), abs=0.5)


def test_deterministic_for_a_seed_and_noise_is_gaussian() -> None:
    a = PanoramaRenderer(SCENE, CAL, lighting=STEADY, seed=3)
    b = PanoramaRenderer(SCENE, CAL, lighting=STEADY, seed=3)
    clean = PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0)
    args = (SCENE.camera.position, 0.0, 1.2, (5.4, 3.9), 0.0, SCENE.obstacle_mask())
    first = a.render(*args, np.random.default_rng(4))
    assert np.array_equal(first, b.render(*args, np.random.default_rng(4)))
    assert not np.array_equal(first, a.render(*args, np.random.default_rng(5)))
    noise = first.astype(float) - clean.render(*args, np.random.default_rng(4))
    inside = (clean.render(*args, np.random.default_rng(4)) > 10).all(axis=2) & (first < 245).all(axis=2)
    assert noise[inside].std() == pytest.approx(3.0, abs=0.2) and abs(noise[inside].mean()) < 0.2


def test_cameras_follow_the_world() -> None:
    world = SimWorld(SCENE)
    renderer = PanoramaRenderer(SCENE, CAL)
    stationary = SimPanoramicCamera.stationary(world, renderer, np.random.default_rng(0))
    mobile = SimPanoramicCamera.mobile(world, renderer, np.random.default_rng(1))
    first = mobile.latest()
    assert first is mobile.latest()  # one frame per instant, whoever asks
    assert first.image.shape == CAL.shape and first.image.dtype == np.uint8 and first.camera == "mobile"
    world.set_command(Command(0.0, 1.0, 0.0))
    for _ in range(25):
        world.step(0.02)
    second = mobile.latest()
    assert second.seq == first.seq + 1 and second.stamp == pytest.approx(0.5)
    assert world.pose.yaw != SCENE.robot.yaw
    # the person is where the world's true pose (yaw included) says
    subject = world.subject_position()
    quiet = PanoramaRenderer(SCENE, CAL, lighting=STEADY, noise_sigma=0.0)
    columns = _person_columns(quiet, (world.pose.x, world.pose.y), world.pose.yaw, 1.0, subject)
    expected = CAL.heading_to_column(bearing((world.pose.x, world.pose.y), subject) - world.pose.yaw)
    assert abs(_centre(columns, CAL.width) - expected) <= 1.0
    assert stationary.latest().camera == "stationary"


@pytest.mark.parametrize(
    "eye, yaw, subject, t, lighting",
    [
        (SCENE.camera.position, SCENE.camera.yaw, (5.4, 3.9), 3.0, Lighting()),
        ((4.35, 0.9), -2.5, (1.0, 1.8), 7.0, Lighting(gradient=0.3)),  # a lamp carried round: per-pixel light
        ((3.0, 4.5), 3.0, (1.02, 4.78), 11.0, Lighting(gradient=0.2)),  # the person on the seam
        ((3.0, 4.5), 0.4, (3.3, 4.6), 0.0, STEADY),  # near enough to fill the rows, head and feet off the image
        ((2.0, 2.0), 1.0, None, 5.0, Lighting()),
    ],
)
def test_fast_kernel_equals_the_reference_bit_for_bit(eye, yaw: float, subject, t: float, lighting: Lighting) -> None:
    occupied = SCENE.obstacle_mask()
    occupied[9, 6:10] = True  # an edited cell: its own surface colour
    reference = PanoramaRenderer(SCENE, CAL, lighting=lighting, seed=2, shade=_compose_reference)
    fast = PanoramaRenderer(SCENE, CAL, lighting=lighting, seed=2)
    expected = reference.render(eye, yaw, 1.1, subject, t, occupied, np.random.default_rng(9))
    image = fast.render(eye, yaw, 1.1, subject, t, occupied, np.random.default_rng(9))
    assert np.array_equal(image, expected)
    assert subject is None or not np.array_equal(image, fast.render(eye, yaw, 1.1, None, t, occupied,
                                                                    np.random.default_rng(9)))


def test_a_frame_renders_in_a_few_ms() -> None:
    warmup()
    renderer = PanoramaRenderer(SCENE, CAL)
    rng = np.random.default_rng(0)
    occupied = SCENE.obstacle_mask()
    best = math.inf
    for k in range(7):  # a moving camera: every frame shaded in full (CPU time: the machine is shared)
        start = time.process_time()
        renderer.render(SCENE.camera.position, 0.1 * k, 1.2, (5.4, 3.9), 0.0, occupied, rng)
        best = min(best, time.process_time() - start)
    assert best < 0.015  # about 4 ms on an idle core (9 ms before issue 11); generous for a loaded CI runner


def test_a_still_camera_rendered_from_its_cached_view_gives_the_same_pixels() -> None:
    """Frames of an unmoving camera are composed from its cached room radiance: the same images as shading each in full,
    while the light drifts, the person walks, the map is edited and a second camera renders in between."""
    lighting = Lighting(period=4.0)  # the gain moves a lot from frame to frame
    cached = PanoramaRenderer(SCENE, CAL, lighting=lighting, seed=3)
    reference = PanoramaRenderer(SCENE, CAL, lighting=lighting, seed=3, shade=_compose_reference)
    occupied = SCENE.obstacle_mask()
    still = (SCENE.camera.position, SCENE.camera.yaw, 1.3)
    mover = ((4.35, 0.9), 1.5708, 1.0)
    frames = [(still, (5.4, 3.9), 0.0), (still, (5.2, 3.7), 0.4), (mover, (5.2, 3.7), 0.4), (still, (5.0, 3.5), 0.8),
              (still, None, 1.1), ((mover[0], mover[1] + 1e-9, 1.0), (4.8, 3.3), 1.5), (still, (4.6, 3.1), 1.9)]
    for k, ((eye, yaw, height), subject, t) in enumerate(frames):
        if k == 4:
            occupied = occupied.copy()
            occupied[9, 6:10] = True  # an edit: the still camera's room is traced and shaded again
        image = cached.render(eye, yaw, height, subject, t, occupied, np.random.default_rng(k))
        expected = reference.render(eye, yaw, height, subject, t, occupied, np.random.default_rng(k))
        assert np.array_equal(image, expected), f"frame {k}"
    assert cached._views[-1].radiance is not None  # the last frames came from the cache

