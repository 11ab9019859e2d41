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
import math
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import viser
import websockets
from websockets.typing import Origin, Subprotocol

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

    def __init__(self, port: int, host: str = "127.0.0.1", origin: str | None = "same",
                 host_header: str | None = None, flood: list[dict[str, Any]] | None = None,
                 flood_hz: float = 0.0):
        # ``host_header`` connects to host:port but names another host (as a DNS-rebinding page would).
        self.url = f"ws://{host_header or f'{host}:{port}'}"
        self.address: dict[str, Any] = {"host": host, "port": port} if host_header else {}
        # A browser tab of the console sends its own origin; None sends none (a script: read-only).
        self.origin = f"http://{host}:{port}" if origin == "same" else origin
        self.flood = flood or []
        self.flood_hz = flood_hz
        self.sent = 0
        self.closed_by_server = threading.Event()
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
                self.url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None, open_timeout=10,
                origin=Origin(self.origin) if self.origin is not None else None, **self.address,
            ) as ws:
                await ws.send(msgspec.msgpack.encode(camera_message()))
                self.connected.set()

                async def reader() -> None:
                    async for raw in ws:
                        self.messages += 1
                        self.bytes += len(raw)

                read = asyncio.ensure_future(reader())
                if self.flood:
                    await self._flood(ws, read)
                while not self._closing:
                    try:
                        msg = await asyncio.wait_for(self._outbox.get(), timeout=0.1)
                    except TimeoutError:
                        if read.done():
                            return
                        continue
                    await ws.send(msgspec.msgpack.encode(msg))
                    self.sent += 1
                read.cancel()
        except Exception as exc:  # reported to the caller; a benchmark client must not raise on its thread
            self.error = f"{type(exc).__name__}: {exc}"
            self.connected.set()

    async def _flood(self, ws: Any, read: Any) -> None:
        """Send the flood messages round-robin at ``flood_hz`` until closed (by us or by the server)."""
        encoded = [msgspec.msgpack.encode(m) for m in self.flood]
        period = 1.0 / self.flood_hz
        next_t = time.monotonic()
        while not self._closing and not read.done():
            try:
                await ws.send(encoded[self.sent % len(encoded)])
            except websockets.ConnectionClosed:
                self.closed_by_server.set()
                return
            self.sent += 1
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
        if read.done():
            self.closed_by_server.set()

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


def _estopped(console: Any) -> bool:
    snap = console.session.snapshot
    return snap is not None and bool(snap.estopped)


def flood_messages(console: Any) -> list[dict[str, Any]]:
    """What a hostile client sends over and over: props other than ``value`` on E-STOP, NaN and huge values, clicks
    and camera messages (see ``app.console.gate``)."""
    estop = console.estop._impl.uuid
    return [
        {"type": "GuiUpdateMessage", "uuid": estop, "updates": {"removed": True}},
        {"type": "GuiUpdateMessage", "uuid": estop, "updates": {"update_cb": []}},
        {"type": "GuiUpdateMessage", "uuid": "no-such-control", "updates": {"value": float("nan")}},
        {"type": "GuiUpdateMessage", "uuid": "no-such-control", "updates": {"value": 1e9}},
        {"type": "ScenePointerMessage", "event_type": "click", "ray_origin": (1.0, 1.0, 5.0),
         "ray_direction": (0.0, 0.0, -1.0), "screen_pos": ((0.5, 0.5),), "modifier": None},
        camera_message(),
    ]


def run(quick: bool = False) -> list[dict]:
    from app.console import Console
    from app.setup import build_setup
    from core.scene import load_scene

    seconds = 5.5 if quick else 12.0
    scene = load_scene()
    results: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        console = Console(scene, build_setup, port=0, runs_dir=Path(tmp),
                          save_dir=Path(tmp))
        console.start()
        clients: list[WireClient] = []
        flooders: list[WireClient] = []
        try:
            console.runtime.submit(SetTracking(True))
            idle = _measure(console, seconds)
            clients = [WireClient(console.port) for _ in range(4)]
            for c in clients:
                c.connected.wait(10.0)
            start_bytes = sum(c.bytes for c in clients)
            watched = _measure(console, seconds)
            received = (sum(c.bytes for c in clients) - start_bytes) / len(clients) / seconds
            flood = flood_messages(console)
            flooders = [WireClient(console.port, flood=flood, flood_hz=FLOOD_HZ) for _ in range(FLOOD_CLIENTS)]
            for c in flooders:
                c.connected.wait(10.0)
            flooded = _measure(console, seconds)
            sent = sum(c.sent for c in flooders)
            estopped_by_flood = _estopped(console)
            # E-STOP still works during the flood: a watching tab presses it; time until the snapshot says so.
            pressed = time.monotonic()
            clients[0].send({"type": "GuiUpdateMessage", "uuid": console.estop._impl.uuid, "updates": {"value": True}})
            while not _estopped(console) and time.monotonic() - pressed < 5.0:
                time.sleep(0.005)
            estop_latency = time.monotonic() - pressed if _estopped(console) else math.inf
            errors = [c.error for c in clients + flooders if c.error and "1008" not in c.error]
        finally:
            for c in clients + flooders:
                c.close()
            console.stop()
    target = scene.planner.control_rate_hz
    for label, m in (("0 clients", idle), ("4 clients", watched), (f"{FLOOD_CLIENTS} flooding clients", flooded)):
        results.append({"name": f"console control loop, {label}", "value": m["hz"], "unit": "Hz",
                        "target_hz": target, "ratio_to_target": m["hz"] / target, "overruns": m["overruns"]})
        results.append({"name": f"console control cycle p95, {label}", "value": m["p95_ms"], "unit": "ms"})
    results.append({"name": "console pose updates, 4 clients", "value": watched["poses_hz"], "unit": "Hz"})
    results.append({"name": "console field/image updates, 4 clients", "value": watched["fields_hz"], "unit": "Hz"})
    results.append({"name": "console bytes per client", "value": received / 1e3, "unit": "kB/s",
                    "client_errors": errors})
    results.append({"name": f"flood messages sent by {FLOOD_CLIENTS} clients", "value": sent / seconds,
                    "unit": "msg/s", "estopped_by_flood": estopped_by_flood})
    results.append({"name": "E-STOP latency during the flood (press to latched snapshot)", "value": estop_latency * 1e3,
                    "unit": "ms", "control_period_ms": 1e3 / target})
    return results


#: The flood case: this many clients, each sending hostile messages at this rate (5x the gate's per-client budget).
FLOOD_CLIENTS = 20
FLOOD_HZ = 200.0


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
