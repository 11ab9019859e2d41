"""The console attacked over the wire: a raw websocket client that tries everything a hostile page or script could.

Shows, with and without the token: no prop other than ``value`` reaches any control (so nothing can remove, hide,
disable or re-wire E-STOP); NaN, inf, huge and negative values on every numeric input are refused and change
nothing; a foreign Origin or Host is refused at the handshake and a client without Origin is read-only; a flood from
20 clients neither silences E-STOP nor stops the control loop nor stops a new tab building its panel; an E-STOP
pressed during a scene reload holds in the new runtime. Also that viser still has the shape the gate hooks into.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import time
import urllib.error
import urllib.request

import pytest
import viser
from support import wait_for
from viser.infra import _infra

import app.console.gate as gate_module
from app.benchmarks.console import FLOOD_CLIENTS, WireClient, flood_messages
from app.console import Console
from app.console.gate import OriginPolicy, Standing, value_refusal
from app.console.security import Access
from app.pipeline import ResetEStop, SetTracking
from core.limits import PLANNER_LIMITS

# End to end on the wall clock: raw websocket clients against a served console (its runtime on real threads).
pytestmark = pytest.mark.wallclock


def gui_update(handle, updates: dict) -> dict:
    return {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": updates}


def press(handle) -> dict:
    return gui_update(handle, {"value": True})


def connect(console, **kwargs) -> WireClient:
    wc = WireClient(console.port, **kwargs)
    assert wc.connected.wait(10.0) and not wc.error, wc.error
    return wc


def panel_of(console, count: int):
    assert wait_for(lambda: len(console.panels) >= count, 5.0)
    return max(console.panels.values(), key=lambda p: p.client_id)


def every_input(console, panel) -> list:
    """Every input handle a tab can address: the shared ones and its own."""
    shared = list(console.server.gui._gui_input_handle_from_uuid.values())
    own = list(panel.client.gui._gui_input_handle_from_uuid.values())
    return shared + own


def state_fields(handle) -> dict:
    """Everything a client might try to set on a handle: its internal state and its props, except ``value``."""
    names = {f.name for f in dataclasses.fields(handle._impl)}
    names |= {f.name for f in dataclasses.fields(handle._impl.props)}
    return {n: getattr(handle._impl, n, None) if hasattr(handle._impl, n) else getattr(handle._impl.props, n)
            for n in sorted(names - {"value"})}


def estop_latches(console, wc: WireClient, within_s: float = 0.5) -> float:
    """Press E-STOP from ``wc``; the latch engages within ``within_s`` and the next snapshot commands zero."""
    if console.session.latch.engaged:
        console.session.reset_estop("test")
        assert wait_for(lambda: not console.session.latch.engaged, 3.0)
    assert wait_for(lambda: not console.session.snapshot.estopped, 3.0)
    t0 = time.monotonic()
    wc.send(press(console.estop))
    assert wait_for(lambda: console.session.latch.engaged, within_s), "E-STOP did not latch"
    latched = console.session.latch.state.at - t0
    assert wait_for(lambda: console.session.snapshot.estopped and console.session.snapshot.command.v == 0.0, 1.0), (
        console.session.snapshot, console.session.stats()["control"])
    return latched


# ---- props other than value, from every kind of client


@pytest.fixture
def unlimited(monkeypatch):
    """No rate limit for this test's connections, so every hostile message is judged by validation, not dropped."""
    monkeypatch.setattr(gate_module, "MESSAGE_RATE_HZ", 1e6)
    monkeypatch.setattr(gate_module, "MESSAGE_BURST", 1e6)
    monkeypatch.setattr(gate_module, "FLOOD_STRIKES", 10**9)


@pytest.mark.parametrize("token", [False, True], ids=["no-token", "token"])
def test_no_client_can_change_any_prop_but_value_of_any_control(scene, tmp_path, make_setup, token, unlimited):
    c = Console(scene, make_setup, port=0, save_dir=tmp_path, runs_dir=tmp_path)
    c.access = Access("192.0.2.1", token="s3cret-token")  # the token is required, as off loopback
    c.start()
    wc = connect(c)
    try:
        panel = panel_of(c, 1)
        if token:
            wc.send(gui_update(panel.token, {"value": "s3cret-token"}))
            time.sleep(0.2)
            unlock = next(h for h in panel.client.gui._gui_input_handle_from_uuid.values()
                          if getattr(h, "label", "") == "Unlock controls")
            wc.send(press(unlock))
            assert wait_for(lambda: c.access.allowed(panel.client_id), 3.0)
        handles = every_input(c, panel)
        before = {h._impl.uuid: (state_fields(h), list(h._impl.update_cb)) for h in handles}
        hostile = {"removed": True, "update_cb": [], "disabled": True, "visible": False, "min": -1e9, "max": 1e9,
                   "options": ["evil"], "label": "pwned", "sync_cb": None, "is_button": False, "hint": "x",
                   "color": "blue", "order": -5.0, "step": 1e9, "precision": 99}
        sent = 0
        for h in handles:
            for prop in sorted(set(state_fields(h)) | set(hostile)):
                wc.send(gui_update(h, {prop: hostile.get(prop, 12345)}))
                wc.send(gui_update(h, {"value": h.value, prop: hostile.get(prop, 12345)}))  # smuggled beside value
                sent += 2
        assert sent > 200
        time.sleep(1.0)
        for h in handles:
            fields, callbacks = before[h._impl.uuid]
            assert state_fields(h) == fields, f"{getattr(h, 'label', h)} changed"
            assert list(h._impl.update_cb) == callbacks, f"{getattr(h, 'label', h)} re-wired"
        assert c.gate.dropped == 0, "every message was judged (none dropped by the rate limit)"
        refused = [e for e in c.session.events.recent() if "clients may change only 'value'" in e["message"]]
        assert refused, "the refusals are in the event log"
        estop_latches(c, wc)
    finally:
        wc.close()
        c.stop()


# ---- values: NaN, inf, huge, negative, the wrong type


HOSTILE_VALUES = [math.nan, math.inf, -math.inf, 1e9, -1e9, 1e308, -1.0, 0.0, "0.5", None, [0.5], {"v": 1}, True]


def test_every_numeric_input_refuses_hostile_values_and_nothing_changes(unlimited, console):
    wc = connect(console)
    try:
        panel = panel_of(console, 1)
        settings = console.session.snapshot.settings
        numeric = [h for h in every_input(console, panel)
                   if isinstance(h, (viser.GuiSliderHandle, viser.GuiNumberHandle))]
        assert len(numeric) >= 4
        for h in numeric:
            for value in HOSTILE_VALUES:
                if value_refusal(h, value) is None:
                    continue  # a valid value (e.g. 0.0 on a slider from 0): not hostile for this control
                wc.send(gui_update(h, {"value": value}))
        time.sleep(1.0)
        assert console.session.snapshot.settings == settings
        for h in numeric:
            assert math.isfinite(h.value) and h.min <= h.value <= h.max
        # The commanded velocity stays finite and inside the base's limits while tracking.
        console.session.runtime.submit(SetTracking(True))
        r = console.scene.robot
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            cmd = console.session.snapshot.command
            assert math.isfinite(cmd.v) and math.isfinite(cmd.omega)
            assert abs(cmd.v) <= r.max_speed + 1e-9 and abs(cmd.omega) <= r.max_turn_rate + 1e-9
            time.sleep(0.05)
        refused = [e for e in console.session.events.recent() if e["kind"] == "refused"]
        assert refused and any("must be" in e["message"] or "expected" in e["message"] for e in refused)
        # A new tab still builds every panel.
        wc2 = connect(console)
        try:
            panel2 = panel_of(console, 2)
            assert panel2.c.value == pytest.approx(settings.c)
        finally:
            wc2.close()
    finally:
        wc.close()


@pytest.mark.parametrize("value, ok", [(math.nan, False), (math.inf, False), (2.0, False), (0.01, False),
                                       ("1.0", False), (True, False), (0.6, True), (1.5, True)])
def test_value_refusal_for_the_gain_slider(console, value, ok):
    wc = connect(console)
    try:
        panel = panel_of(console, 1)
        assert (value_refusal(panel.c, value) is None) is ok
        assert panel.c.min == PLANNER_LIMITS["c"].minimum and panel.c.max == PLANNER_LIMITS["c"].maximum
    finally:
        wc.close()


def test_dropdown_text_and_checkbox_values_are_checked(console):
    wc = connect(console)
    try:
        panel = panel_of(console, 1)
        assert value_refusal(panel.ordering, "no such ordering") is not None
        assert value_refusal(panel.ordering, 3) is not None
        assert value_refusal(panel.ordering, panel.ordering.options[1]) is None
        assert value_refusal(panel.show_goals, "yes") is not None and value_refusal(panel.show_goals, False) is None
        assert value_refusal(panel.save_name, "x" * 10_000) is not None
        assert value_refusal(panel.save_name, "bad\x00name") is not None
        assert value_refusal(panel.save_name, "Küche 実験 😀") is None
        assert value_refusal(console.estop, "press") is not None and value_refusal(console.estop, True) is None
    finally:
        wc.close()


# ---- origin and host


def test_foreign_origin_and_rebinding_host_are_refused_at_the_handshake(console):
    for kwargs in ({"origin": "http://evil.example"}, {"origin": "null"},
                   {"origin": f"http://127.0.0.1:{console.port}.evil.example"},
                   {"origin": f"http://127.0.0.1:{console.port + 1}"},
                   {"host_header": f"evil.example:{console.port}", "origin": f"http://evil.example:{console.port}"}):
        wc = WireClient(console.port, **kwargs)
        assert wc.connected.wait(10.0)
        assert "403" in wc.error, (kwargs, wc.error)
        wc.close()
    assert console.gate.refused_handshakes >= 5
    assert not console.panels or all(p.client_id is not None for p in console.panels.values())
    # Plain HTTP with a rebinding Host is refused too; with the console's own it is served.
    req = urllib.request.Request(f"http://127.0.0.1:{console.port}/", headers={"Host": "evil.example"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=5)
    assert err.value.code == 403
    assert urllib.request.urlopen(f"http://127.0.0.1:{console.port}/", timeout=5).status == 200


def test_a_client_without_origin_is_read_only_but_may_estop(console):
    wc = connect(console, origin=None)
    try:
        panel = panel_of(console, 1)
        start = next(h for h in panel.gated if getattr(h, "label", "") == "Start tracking")
        wc.send(press(start))
        time.sleep(0.6)
        assert not console.session.snapshot.tracking, "a script without Origin must not start the robot"
        estop_latches(console, wc)
    finally:
        wc.close()


@pytest.mark.parametrize("host, origin, standing", [
    ("127.0.0.1:8080", "http://127.0.0.1:8080", Standing.CONTROL),
    ("localhost:8080", "http://localhost:8080", Standing.CONTROL),
    ("[::1]:8080", "http://[::1]:8080", Standing.CONTROL),
    ("127.0.0.1:8080", None, Standing.READ_ONLY),
    ("127.0.0.1:8080", "http://127.0.0.1:8081", Standing.REFUSED),
    ("127.0.0.1:8080", "https://127.0.0.1:8080", Standing.REFUSED),
    ("127.0.0.1:8080", "http://evil.example", Standing.REFUSED),
    ("evil.example:8080", "http://evil.example:8080", Standing.REFUSED),  # DNS rebinding
    ("robot.lab:8080", "http://robot.lab:8080", Standing.CONTROL),  # --allow-host robot.lab
    ("robot.lab.evil.example:8080", "http://robot.lab.evil.example:8080", Standing.REFUSED),
    ("proxy.lab", "https://proxy.lab", Standing.CONTROL),  # --allow-host proxy.lab --allow-origin https://proxy.lab
    ("proxy.lab", "https://proxy.lab.evil.example", Standing.REFUSED),
    ("127.0.0.1:8080", "http://user@127.0.0.1:8080", Standing.REFUSED),
    ("", "http://127.0.0.1:8080", Standing.REFUSED),
    ("127.0.0.1:99999", None, Standing.REFUSED),
])
def test_origin_policy(host, origin, standing):
    policy = OriginPolicy.build(("robot.lab", "proxy.lab"), ("https://proxy.lab",))
    assert policy.standing(host, origin)[0] is standing


# ---- load


def test_a_flood_from_twenty_clients_neither_silences_estop_nor_stalls_control(console):
    watchers = [connect(console) for _ in range(3)]
    panel_of(console, 3)
    console.session.runtime.submit(SetTracking(True))
    flooders = [WireClient(console.port, flood=flood_messages(console), flood_hz=200.0) for _ in range(FLOOD_CLIENTS)]
    try:
        for f in flooders:
            assert f.connected.wait(10.0)
        cycles = console.session.stats()["control"].cycles
        time.sleep(3.0)
        grew = console.session.stats()["control"].cycles - cycles
        assert grew >= 24, f"control ran {grew} cycles in 3 s under the flood"  # 10 Hz, with slack for 2 cores
        assert all(t.alive for t in console.session.runtime.threads)
        latencies = [estop_latches(console, wc) for wc in watchers]
        print(f"E-STOP latch latency under a {FLOOD_CLIENTS}-client flood: "
              f"{', '.join(f'{x * 1e3:.0f} ms' for x in latencies)}")
        period = 1.0 / console.scene.planner.control_rate_hz
        assert max(latencies) <= period, "E-STOP latches within one control period for every tab"
        assert not console.estop._impl.removed and console.estop._impl.update_cb
        # A new tab still builds its whole panel during the flood.
        late = connect(console)
        try:
            panel = panel_of(console, 4)
            assert panel.c is not None and panel.ordering is not None
        finally:
            late.close()
        assert console.gate.dropped > 0
        # A connection that keeps sending what is refused or dropped is closed (hostile props sent to E-STOP too).
        assert wait_for(lambda: all(f.closed_by_server.is_set() for f in flooders), 15.0)
        estop_latches(console, watchers[0])
    finally:
        for f in flooders:
            f.close()
        for wc in watchers:
            wc.close()


def test_malformed_and_oversized_messages_close_only_that_connection(console):
    import asyncio

    import websockets

    async def send_raw(payload: bytes) -> str:
        async with websockets.connect(f"ws://127.0.0.1:{console.port}", origin=f"http://127.0.0.1:{console.port}",
                                      subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            await ws.send(payload)
            try:
                await asyncio.wait_for(ws.recv(), 5.0)
                async for _ in ws:
                    pass
            except websockets.ConnectionClosed as exc:
                return str(exc.rcvd.code if exc.rcvd else exc)
            return "open"

    for payload in (b"\xff\x00garbage", b"\x93\x01\x02\x03", b"x" * (2 << 20)):
        code = asyncio.run(asyncio.wait_for(send_raw(payload), 10.0))
        assert code in ("1003", "1009"), code
    wc = connect(console)
    wc.close()


# ---- E-STOP across a reload


def test_estop_pressed_during_a_reload_stays_latched_in_the_new_runtime(console, monkeypatch):
    wc = connect(console)
    try:
        panel_of(console, 1)
        old = console.session.runtime
        original_stop = old.stop

        def slow_stop() -> None:  # the moment a press used to be lost: the old runtime is shutting down
            wc.send(press(console.estop))
            assert wait_for(lambda: console.session.latch.engaged, 2.0)
            original_stop()

        monkeypatch.setattr(old, "stop", slow_stop)
        assert console.load_scene(None, "l_room")
        new = console.session.runtime
        assert new is not old
        assert wait_for(lambda: new.snapshot is not None, 3.0)
        assert new.snapshot.estopped and new.snapshot.command.v == 0.0
        new.submit(SetTracking(True))
        time.sleep(0.5)
        assert not new.snapshot.tracking, "tracking does not start while the latch holds"
        new.submit(ResetEStop())
        assert wait_for(lambda: not new.snapshot.estopped, 2.0)
    finally:
        wc.close()


# ---- viser's shape: the hooks must still fit


def test_viser_still_has_the_shape_the_gate_hooks_into():
    assert viser.__version__ == "1.1.1", "the gate is written against viser 1.1.1's internals: re-check it"
    worker = inspect.getsource(_infra.WebsockServer._background_worker)
    assert "_message_consumer(connection, handle_incoming, message_class)" in worker
    assert "websockets.asyncio.server.serve(" in worker and "process_request=" in worker
    assert "max_size=" in worker
    consumer = inspect.signature(_infra._message_consumer)
    assert list(consumer.parameters) == ["websocket", "handle_message", "message_class"]
    gui = inspect.getsource(viser._gui_api.GuiApi._handle_gui_updates)
    assert "setattr(handle_state, prop_name, prop_value)" in gui, "viser's update handler changed: re-check the gate"
