"""A crafted recording cannot make the reader or the replay allocate without bound or fail.

Shows: the size a PNG or JPEG header states is read exactly (against OpenCV's own encoder, any size); an image whose
header claims more than ``MAX_SIDE_PX`` a side is refused before it is decoded, and a truncated or foreign one is
refused too; recorded overlays whose boxes do not lie on their view (negative, huge, off the bottom) are left out of
the replayed view and counted (the replay's notes say so: tests/app/test_replay.py), and never raise.
"""

from __future__ import annotations

import base64
import struct
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.console.layers import draw_camera_view
from app.console.replay import CameraTrack
from app.recording.images import MAX_SIDE_PX, decode_bounded, encoded_size
from app.recording.messages import CameraOverlay, heat_levels, heat_levels_png
from core.errors import ViewpointError


@settings(max_examples=30, deadline=None)
@given(width=st.integers(1, 300), height=st.integers(1, 200), fmt=st.sampled_from([".png", ".jpg"]))
def test_the_stated_size_is_the_encoders(width: int, height: int, fmt: str) -> None:
    ok, data = cv2.imencode(fmt, np.zeros((height, width, 3), np.uint8))
    assert ok
    assert encoded_size(data.tobytes()) == (width, height)
    image = decode_bounded(data.tobytes(), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (height, width, 3)


def _png_claiming(width: int, height: int) -> bytes:
    """A PNG signature and IHDR chunk claiming ``width`` × ``height`` (8-bit grey), then a tiny IDAT and IEND."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


def _jpeg_claiming(width: int, height: int) -> bytes:
    """A real small JPEG whose start-of-frame segment is rewritten to claim ``width`` × ``height``."""
    ok, data = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    assert ok
    raw = bytearray(data.tobytes())
    i = raw.index(b"\xff\xc0")
    raw[i + 5:i + 9] = struct.pack(">HH", height, width)
    return bytes(raw)


@pytest.mark.parametrize("make", [_png_claiming, _jpeg_claiming])
@pytest.mark.parametrize("size", [(MAX_SIDE_PX + 1, 8), (8, MAX_SIDE_PX + 1), (60_000, 60_000), (0, 8)])
def test_an_image_claiming_too_many_pixels_is_refused_undecoded(make, size) -> None:
    data = make(*size)
    assert encoded_size(data) == size
    assert decode_bounded(data, cv2.IMREAD_UNCHANGED) is None


@pytest.mark.parametrize("data", [b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8", b"\xff\xd8\xff\xda\x00\x02", b"GIF89a",
                                  b"\xff\xd8\xff\xe0\x00\x00", b"\xff\xd8\xff\xc0\x00\x11\x08"])
def test_cut_or_foreign_images_are_refused(data: bytes) -> None:
    assert decode_bounded(data, cv2.IMREAD_COLOR) is None


def test_a_score_map_claiming_too_many_pixels_is_not_a_score_map() -> None:
    bomb = base64.b64encode(_png_claiming(60_000, 60_000)).decode("ascii")
    with pytest.raises(ValueError, match="at most"):
        heat_levels(bomb)
    assert heat_levels(heat_levels_png(np.arange(12.0).reshape(3, 4))).shape == (3, 4)


VIEW = np.zeros((360, 1440, 3), np.uint8)
SCORES = heat_levels_png(np.random.default_rng(0).random((20, 50)))


@pytest.mark.parametrize("overlay", [
    CameraOverlay((10**30, 0, 1, 1), None, None, None),
    CameraOverlay((-5, -5, 10, 10), None, None, None),
    CameraOverlay(None, (0, 0, 10**6, 10**5), None, SCORES),
    CameraOverlay(None, (-100, -50, 100, 100), None, SCORES),
    CameraOverlay(None, (100, 300, 100, 100), None, SCORES),  # off the bottom
    CameraOverlay(None, None, (0, 0, -1, 10), None),
])
def test_an_overlay_off_its_view_is_left_out_and_counted(overlay: CameraOverlay) -> None:
    assert not overlay.fits(VIEW.shape[1], VIEW.shape[0])
    track = CameraTrack(480)
    track.add(0.0, VIEW, overlay)
    assert track.unfit_overlays == 1
    assert np.array_equal(track.at(0.0), draw_camera_view(VIEW, width=480))  # the bare view


def test_an_overlay_across_the_seam_is_on_its_view() -> None:
    overlay = CameraOverlay((1400, 0, 100, 50), (1300, 100, 300, 200), (1420, 120, 40, 60), SCORES)
    assert overlay.fits(VIEW.shape[1], VIEW.shape[0])
    track = CameraTrack(480)
    track.add(0.0, VIEW, overlay)
    assert track.unfit_overlays == 0
    assert not np.array_equal(track.at(0.0), draw_camera_view(VIEW, width=480))


def test_a_frame_that_is_not_an_image_is_one_line() -> None:
    with pytest.raises(ViewpointError, match="not a BGR uint8 image"):
        CameraTrack(480).add(0.0, np.zeros((4, 4), np.uint8))
