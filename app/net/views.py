"""Reduced camera views over the bus: a camera node's :class:`ViewMaker` and the console's :class:`RemoteViews`.

A camera node renders its panorama at a low rate (``--view-hz``, default :data:`DEFAULT_VIEW_HZ`) with the project's
renderer (``drivers.sim.panoramic``, the cylinder the in-process vision mode renders), reduces it to
:data:`VIEW_WIDTH` px wide, JPEG-encodes it and publishes it on ``camera/<name>/view`` as an
``app.net.messages.View``, sealed like every message. 480 × 120 px at quality :data:`VIEW_QUALITY` is 10–15 KB;
even pure noise stays far under ``MAX_PAYLOAD_BYTES``.

:class:`RemoteViews` keeps the newest view of each camera node the scene names, as received (the bus's callback only
stores it), and decodes it when the console asks (at most the console's redraw rate, whatever a sender's rate): with
:func:`app.recording.images.decode_bounded` after checking the size its header states against
:data:`MAX_VIEW_SIDE_PX`. Anything else is dropped and counted by reason (``dropped``), and the last good image stays.
"""

from __future__ import annotations

import base64
import binascii
import collections
import threading

import cv2
import numpy as np

from app.net.envelope import Message
from app.net.keys import Kind, Topic, every
from app.net.messages import View
from app.net.robot import Transport
from app.recording.images import decode_bounded, encoded_size
from core.messages import Pose2D
from core.scene import Scene

#: Views a camera node publishes per second by default (``--view-hz``; 0: none).
DEFAULT_VIEW_HZ = 1.0
#: The width (px) of a published view: the console's camera views are drawn this wide.
VIEW_WIDTH = 480
#: JPEG quality of a published view (as the console's own camera views).
VIEW_QUALITY = 70
#: A received view whose header claims more than this (px) on a side is dropped undecoded: two of the views nodes
#: send side by side (the decoder's own cap, 8192 px, would still let one message ask for 200 MB).
MAX_VIEW_SIDE_PX = 2 * VIEW_WIDTH


class ViewMaker:
    """Renders a simulated camera node's views (``scene``'s room, the renderer's drifting light, noise from ``seed``)
    and encodes them: RGB cylinder → :data:`VIEW_WIDTH` px wide (area averaging) → JPEG → base64."""

    def __init__(self, scene: Scene, height: float, seed: int) -> None:
        from drivers.sim.panoramic import PanoramaRenderer, warmup

        warmup()  # compile (or load) the kernels now, not in the first frame of the node's loop
        self.height = height
        self._renderer = PanoramaRenderer(scene, seed=seed)
        self._rng = np.random.default_rng([seed, 3])

    def render(self, pose: Pose2D, subject: tuple[float, float], t: float, occupied: np.ndarray) -> np.ndarray:
        """The full panorama (RGB uint8) from the camera at ``pose`` (world m, rad) with the person at ``subject``
        (world m) at simulation time ``t`` (s) on the map ``occupied``."""
        return self._renderer.render((pose.x, pose.y), pose.yaw, self.height, subject, t, occupied, self._rng)

    def view(self, pose: Pose2D, subject: tuple[float, float], t: float, occupied: np.ndarray,
             stamp: float) -> View:
        """The published view of :meth:`render`'s frame, stamped ``stamp`` (UNIX s)."""
        return encode_view(self.render(pose, subject, t, occupied), stamp)


def encode_view(image: np.ndarray, stamp: float) -> View:
    """``image`` (RGB uint8 (h, w, 3)) reduced to :data:`VIEW_WIDTH` px wide and JPEG-encoded, stamped ``stamp``."""
    h, w = image.shape[:2]
    small = cv2.resize(image, (VIEW_WIDTH, max(1, round(h * VIEW_WIDTH / w))), interpolation=cv2.INTER_AREA)
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, VIEW_QUALITY])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return View(base64.b64encode(jpeg.tobytes()).decode("ascii"), stamp)


class RemoteViews:
    """The newest view of each camera node in ``labels`` (node name -> the name the console shows), from the bus."""

    def __init__(self, bus: Transport, labels: dict[str, str]) -> None:
        self.labels = dict(labels)
        self._pending: dict[str, View] = {}  # received, not decoded yet
        self._stamps: dict[str, float] = {}  # the newest stamp received from each node
        self._images: dict[str, np.ndarray] = {}  # the last good image of each node (RGB)
        self._lock = threading.Lock()
        self.dropped: collections.Counter[str] = collections.Counter()
        self._unsubscribe = bus.subscribe(every(bus.site, Kind.CAMERA, Topic.VIEW), View, self.receive)

    def close(self) -> None:
        """End the subscription (the bus is the set-up's to close)."""
        self._unsubscribe()

    def receive(self, message: Message) -> None:
        """Keep a node's view if it is newer than the last (the bus's callback: it only stores)."""
        name = message.sender  # the envelope checked that the sender is the node the key names
        view: View = message.body
        with self._lock:
            if name not in self.labels:
                self.dropped["unknown camera"] += 1
            elif view.stamp > self._stamps.get(name, -np.inf):
                self._stamps[name] = view.stamp
                self._pending[name] = view

    def images(self, width: int) -> dict[str, np.ndarray]:
        """Each camera's latest good view, ``width`` px wide: console name -> RGB uint8 (h, width, 3)."""
        with self._lock:
            pending, self._pending = self._pending, {}
        for name, view in pending.items():
            image, why = _decode(view.jpeg)
            if image is None:
                self.dropped[why] += 1
            else:
                self._images[name] = image
        out = {}
        for name, image in self._images.items():
            h, w = image.shape[:2]
            out[self.labels[name]] = image if w == width else cv2.resize(
                image, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
        return out


def _decode(text: str) -> tuple[np.ndarray | None, str]:
    """A view's RGB image, or None and why it was refused."""
    try:
        data = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        return None, "not base64"
    size = encoded_size(data)
    if size is None or not data.startswith(b"\xff\xd8"):  # a PNG states its size too, but views are JPEG
        return None, "not a JPEG"
    if not (0 < size[0] <= MAX_VIEW_SIDE_PX and 0 < size[1] <= MAX_VIEW_SIDE_PX):
        return None, "bad size"
    image = decode_bounded(data, cv2.IMREAD_COLOR)
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        return None, "undecodable"
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), ""
