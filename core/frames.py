"""The frame message: one timestamped camera image, as delivered by a camera driver."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """One camera image.

    ``image`` is (H, W, 3) uint8 in **RGB** order, indexed ``[row, col]``: a cylinder panorama or a raw donut image,
    whichever the camera's ``PanoramaCalibration`` says it delivers. ``stamp`` (s) is when it was captured, on the
    clock of the driver that captured it; ``camera`` names the camera; ``seq`` counts frames from 0 per camera.
    Treat ``image`` as read-only: the same frame may be handed to several readers.
    """

    image: np.ndarray = field(repr=False)
    stamp: float
    camera: str
    seq: int
