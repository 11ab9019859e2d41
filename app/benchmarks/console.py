"""Console benchmark: does the control loop keep its rate while browsers watch?

Runs the console on the default scene (ideal observations, so the figure is the console's cost and not the vision
stage's) with tracking on, and measures the control loop's rate and p95 cycle time with 0 and then 4 connected
clients, plus the updater's push rates and the bytes each client receives. The clients are ``WireClient``s:
browserless websocket clients that speak viser's wire protocol and read every message, as a browser tab does, but
render nothing (so the machine's CPU is not spent on software WebGL).

``WireClient`` relies on viser 1.1.1's internal message names (pinned), and is also what the console tests use to
send crafted messages.
"""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

import msgspec
import viser
import websockets

from app.pipeline import SetTracking


def camera_message(look_at: tuple[float, float, float] = (3.0, 3.0, 0.0)) -> dict[str, Any]:
    """A viewer-camera message as a browser sends first (viser treats a client as connected after it)."""
    return {
        "type": "ViewerCameraMessage",
        "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (look_at[0], look_at[1] - 2.5, 6.5),
        "fov": 1.3,
        "near": 0.01,
        "far": 1000.0,
        "image_height": 800,
        "image_width": 1200,
        "look_at": look_at,
        "up_direction": (0.0, 0.0, 1.0),
    }


class WireClient:
    """A browserless viser client on its own thread: connects, sends a camera message, reads everything.

    ``send`` queues a raw client message (a dict with ``"type"``, as viser's ``as_serializable_dict`` makes).
    ``messages`` and ``bytes`` count what the server sent.
    """

    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.url = f"ws://{host}:{port}"
        self.messages = 0
        self.bytes = 0
        self.connected = threading.Event()
        self.error: str = ""
        self._loop = asyncio.new_event_loop()
        self._outbox: asyncio.Queue | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._loop.run_until_complete, args=(self._run(),), daemon=True,
                                        name="wire-client")
        self._thread.start()

    async def _run(self) -> None:
        self._outbox = asyncio.Queue()
        try:
            async with websockets.connect(
                self.url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10
            ) as ws:
                await ws.send(msgspec.msgpack.encode(camera_message()))
                self.connected.set()

                async def reader() -> None:
                    async for raw in ws:
                        self.messages += 1
                        self.bytes += len(raw)

                read = asyncio.ensure_future(reader())
                while not self._closing:
                    try:
                        msg = await asyncio.wait_for(self._outbox.get(), timeout=0.1)
                    except asyncio.TimeoutError:
                        if read.done():
                            return
                        continue
                    await ws.send(msgspec.msgpack.encode(msg))
                read.cancel()
        except Exception as exc:  # reported to the caller; a benchmark client must not raise on its thread
            self.error = f"{type(exc).__name__}: {exc}"
            self.connected.set()

    def send(self, message: dict[str, Any]) -> None:
        assert self._outbox is not None
        self._loop.call_soon_threadsafe(self._outbox.put_nowait, message)

    def close(self) -> None:
        self._closing = True
        self._thread.join(timeout=5.0)


def _measure(console: Any, seconds: float) -> dict[str, float]:
    """Control-loop figures over the next ``seconds`` (its meter keeps the last 5 s, so wait that long first)."""
    time.sleep(seconds)
    stats = console.runtime.stats()["control"]
    return {
        "hz": stats.hz,
        "p95_ms": stats.p95_ms,
        "overruns": float(stats.overruns),
        "poses_hz": console.rates["poses"].hz(),
        "fields_hz": console.rates["fields"].hz(),
    }


def run(quick: bool = False) -> list[dict]:
    from app.console import Console
    from app.runtime import Runtime, build_setup
    from core.scene import load_scene

    seconds = 5.5 if quick else 12.0
    scene = load_scene()
    console = Console(scene, lambda s: Runtime(build_setup(s, observations="ideal")), port=0)
    console.start()
    results: list[dict] = []
    clients: list[WireClient] = []
    try:
        console.runtime.submit(SetTracking(True))
        idle = _measure(console, seconds)
        clients = [WireClient(console.port) for _ in range(4)]
        for c in clients:
            c.connected.wait(10.0)
        start_bytes = sum(c.bytes for c in clients)
        watched = _measure(console, seconds)
        received = (sum(c.bytes for c in clients) - start_bytes) / len(clients) / seconds
        errors = [c.error for c in clients if c.error]
    finally:
        for c in clients:
            c.close()
        console.stop()
    target = scene.planner.control_rate_hz
    for label, m in (("0 clients", idle), ("4 clients", watched)):
        results.append({"name": f"console control loop, {label}", "value": m["hz"], "unit": "Hz",
                        "target_hz": target, "overruns": m["overruns"]})
        results.append({"name": f"console control cycle p95, {label}", "value": m["p95_ms"], "unit": "ms"})
    results.append({"name": "console pose updates, 4 clients", "value": watched["poses_hz"], "unit": "Hz"})
    results.append({"name": "console field/image updates, 4 clients", "value": watched["fields_hz"], "unit": "Hz"})
    results.append({"name": "console bytes per client", "value": received / 1e3, "unit": "kB/s",
                    "client_errors": errors})
    return results


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
