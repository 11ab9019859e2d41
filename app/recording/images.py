"""Images in a recording (JPEG camera views, PNG score maps), decoded only after their header's size is checked.

A recording is a file from anywhere: a 16-byte header can claim 60 000 × 60 000 pixels, and OpenCV would allocate
gigabytes for it (its own cap is 2^30 pixels). Both formats state their size before any pixel data (PNG in the
IHDR chunk at a fixed offset, JPEG in its start-of-frame segment), so :func:`decode_bounded` reads it first and
refuses an image larger than :data:`MAX_SIDE_PX` on either side without decoding it.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

#: The largest side (pixels) of an image a recording may hold: four times the widest panorama the rigs use (1440).
MAX_SIDE_PX = 8192

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic...); C4, C8 and CC are other segments.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
# Markers that stand alone, with no length field: TEM, RST0-7 (and SOI, EOI).
_JPEG_BARE = frozenset({0x01, *range(0xD0, 0xDA)})


def encoded_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels that a PNG or JPEG header states, or None if ``data`` is neither or is cut short."""
    if data.startswith(_PNG_SIGNATURE):
        # Signature, then the IHDR chunk: length (4), type (4), width (4), height (4), all big-endian.
        if len(data) < 24 or data[12:16] != b"IHDR":
            return None
        width, height = struct.unpack(">II", data[16:24])
        return width, height
    if not data.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte before a marker
            i += 1
            continue
        if marker in _JPEG_BARE:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker in _JPEG_SOF:
            if i + 9 > len(data):
                return None
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        if marker == 0xDA or length < 2:  # entropy-coded data before any frame header, or a broken length
            return None
        i += 2 + length
    return None


def decode_bounded(data: bytes, flags: int) -> np.ndarray | None:
    """``cv2.imdecode(data, flags)`` for a PNG or JPEG whose stated size is at most :data:`MAX_SIDE_PX` a side (and
    not empty); None for anything else, without decoding it."""
    size = encoded_size(data)
    if size is None or not (0 < size[0] <= MAX_SIDE_PX and 0 < size[1] <= MAX_SIDE_PX):
        return None
    image: np.ndarray | None = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    return image
