"""The console in a real headless Chromium (Debian's ``/usr/bin/chromium`` driven by Playwright's sync API).

Shows: the page loads and draws the room; Start makes the simulated robot move and E-STOP stops it; an obstacle drawn
by clicking on the floor changes the plan; the ordering dropdown changes the decision-tree mode; the camera views
show images (when the vision stage is available); screenshots go to ``test-output/``. Skips cleanly when Playwright
or Chromium is missing. WebGL renders in software here (2-7 FPS), so waits are generous.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import viser
from support import CHROMIUM, SCREENSHOTS, chromium_context
from support import wait_for as _wait_for

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)", allow_module_level=True)

from app.console import Console  # noqa: E402
from app.pipeline import ResetEStop, SetTracking  # noqa: E402
from app.setup import SetupOptions, build_setup  # noqa: E402
from core.compose import Leaf  # noqa: E402
from core.scene import Ordering, load_scene  # noqa: E402

SINGLE_LEAVES = {Leaf.CONVERGED, Leaf.KAPPA_DESCENT, Leaf.RUNNING, Leaf.DOMINANT_SADDLE, Leaf.BLOCKED, Leaf.NO_TARGET,
                 Leaf.HOLD}  # 1κ: the final kappa descent follows a single objective too



def wait_for(predicate, timeout: float = 10.0, step: float = 0.05) -> bool:
    """``support.wait_for`` with the longer defaults a software-rendered browser needs."""
    return _wait_for(predicate, timeout, step)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    sync_api.expect.set_options(timeout=30_000)
    with sync_api.sync_playwright() as p:
        context = chromium_context(p, tmp_path_factory.mktemp("chromium-profile"))
        yield context
        context.close()


def _serve(observations: str, tmp_path: Path) -> Console:
    scene = load_scene("paper_room")
    console = Console(scene, lambda s: build_setup(s, SetupOptions.parse(observations=observations)), port=0,
                      save_dir=tmp_path, runs_dir=tmp_path / "runs")
    console.start()
    return console


def _open(browser, console: Console):
    page = browser.new_page()
    page.goto(f"http://127.0.0.1:{console.port}/")
    page.wait_for_function("() => document.body && !document.body.innerText.includes('Connecting')", timeout=30_000)
    page.wait_for_function("() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/robot']",
                           timeout=30_000)
    page.wait_for_function("() => window.__viserMutable.nodeRefFromName['/ground']", timeout=30_000)
    assert wait_for(lambda: len(console.panels) == 1, 10.0)
    return page, next(iter(console.panels.values()))


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    c = _serve("ideal", tmp_path_factory.mktemp("scenes"))
    yield c
    c.stop()


@pytest.fixture(scope="module")
def page(browser, console):
    page, _ = _open(browser, console)
    yield page
    page.close()


def _screen_point(console: Console, page, world: tuple[float, float, float]) -> tuple[float, float]:
    """Page coordinates (CSS px) of a world point, from the browser's own camera as it reported it to viser."""
    client = next(iter(console.panels.values())).client
    cam = client.camera
    w, x, y, z = cam.wxyz
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    pc = R.T @ (np.asarray(world) - cam.position)  # OpenCV camera frame: x right, y down, z forward
    box = page.locator("canvas").first.bounding_box()
    f = (box["height"] / 2) / math.tan(cam.fov / 2)
    return box["x"] + box["width"] / 2 + f * pc[0] / pc[2], box["y"] + box["height"] / 2 + f * pc[1] / pc[2]


def test_page_loads_with_the_room_and_the_estop_on_top(page, console):
    estop = page.get_by_role("button", name="E-STOP", exact=True)
    sync_api.expect(estop).to_be_visible()
    box = estop.bounding_box()
    start = page.get_by_role("button", name="Start tracking").bounding_box()
    assert box["y"] < start["y"], "E-STOP sits above every other control"
    sync_api.expect(page.get_by_text("LINK OK")).to_be_visible()
    page.wait_for_function(
        "() => { const n = window.__viserMutable.nodeRefFromName['/ground'];"
        " let t = false; n.traverse(o => { if (o.material && o.material.map) t = true; }); return t; }",
        timeout=30_000,
    )


def test_start_moves_the_robot_and_estop_stops_it(page, console):
    world = console.runtime.setup.world
    x0, y0 = world.pose.x, world.pose.y
    page.get_by_role("button", name="Start tracking").click()
    assert wait_for(lambda: console.runtime.snapshot.tracking, 5.0)
    assert wait_for(lambda: math.hypot(world.pose.x - x0, world.pose.y - y0) > 0.1, 20.0), "the robot moves"
    sync_api.expect(page.get_by_text("TRACKING", exact=True)).to_be_visible()
    clicked = time.monotonic()
    page.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: console.runtime.snapshot.estopped, 3.0)
    snap = console.runtime.snapshot
    assert (snap.command.v, snap.command.omega) == (0.0, 0.0)
    assert wait_for(lambda: abs(world.v) < 1e-6 and abs(world.omega) < 1e-6, 3.0), "the base comes to rest"
    print(f"E-STOP click to zero command: {time.monotonic() - clicked:.2f} s (includes the browser click)")
    sync_api.expect(page.get_by_text("E-STOPPED", exact=True)).to_be_visible()
    page.get_by_role("button", name="Reset E-STOP").click()
    assert wait_for(lambda: not console.runtime.snapshot.estopped, 3.0)


def test_an_obstacle_drawn_by_clicking_changes_the_plan(page, console):
    runtime = console.runtime
    runtime.submit(SetTracking(False))
    page.get_by_role("tab", name="Map").click()
    page.get_by_label("Click tool").click()
    page.get_by_role("option", name="add cell").click()
    panel = next(iter(console.panels.values()))
    assert wait_for(lambda: panel.tool == "add cell", 5.0)
    grid = console.scene.grid
    cells = [(10, 14), (11, 14), (12, 14)]
    assert not any(runtime.pipeline.occupied[iy, ix] for ix, iy in cells)
    before = runtime.snapshot.plan
    for ix, iy in cells:
        cx, cy = grid.cell_center(ix, iy)
        page.mouse.click(*_screen_point(console, page, (float(cx), float(cy), 0.0)))
    assert wait_for(lambda: sum(runtime.pipeline.occupied[iy, ix] for ix, iy in cells) >= 2, 10.0)
    assert wait_for(lambda: runtime.snapshot.plan.stamp > before.stamp + 0.3, 5.0)
    after = runtime.snapshot.plan
    assert not np.array_equal(after.cspace, before.cspace), "the plan is made on the edited map"
    pairs = zip(after.objectives, before.objectives, strict=True)
    changed = any(not np.array_equal(a.labels, b.labels) for a, b in pairs)
    assert changed, "the objectives' boundary conditions follow the new obstacle"
    SCREENSHOTS.mkdir(exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "console_edit.png"))


def test_the_ordering_dropdown_changes_the_decision_tree_mode(page, console):
    runtime = console.runtime
    runtime.submit(ResetEStop())
    runtime.submit(SetTracking(True))
    page.get_by_role("tab", name="Planner").click()
    page.get_by_label("Ordering").click()
    page.get_by_role("option", name="visibility only").click()
    assert wait_for(lambda: runtime.snapshot.settings.ordering is Ordering.VISIBILITY_ONLY, 5.0)
    assert wait_for(lambda: runtime.snapshot.plan.ordering is Ordering.VISIBILITY_ONLY
                    and runtime.snapshot.decision.leaf in SINGLE_LEAVES, 5.0)
    sync_api.expect(page.get_by_text("under φv", exact=False)).to_be_visible()
    page.get_by_label("Ordering").click()
    page.get_by_role("option", name="precision subject to visibility").click()
    assert wait_for(lambda: runtime.snapshot.settings.ordering is Ordering.PRECISION_SUBJECT_TO_VISIBILITY, 5.0)
    assert wait_for(lambda: runtime.snapshot.decision.leaf not in SINGLE_LEAVES - {Leaf.HOLD, Leaf.NO_TARGET}, 5.0)
    page.get_by_role("tab", name="Layers").click()
    SCREENSHOTS.mkdir(exist_ok=True)
    time.sleep(1.0)
    page.screenshot(path=str(SCREENSHOTS / "console.png"))


def test_camera_views_show_images(browser, tmp_path):
    console = _serve("vision", tmp_path)
    try:
        assert console.session.vision is not None, "the console runs the vision stage"
        page, _ = _open(browser, console)
        images = page.locator("img")
        page.wait_for_function(
            "() => [...document.querySelectorAll('img')].filter(i => i.naturalWidth >= 400).length >= 2",
            timeout=30_000,
        )
        sync_api.expect(page.get_by_text("stationary camera").first).to_be_visible()
        assert images.count() >= 2
        SCREENSHOTS.mkdir(exist_ok=True)
        page.screenshot(path=str(SCREENSHOTS / "console_vision.png"))
        page.close()
    finally:
        console.stop()


def test_no_share_button_is_offered(page):
    assert page.get_by_role("button", name="Share").count() == 0


def test_control_loop_keeps_its_rate_with_four_browsers(browser, tmp_path):
    """Four real Chromium tabs (software WebGL, on the same two cores) watch a tracking run: control stays at 10 Hz."""
    console = _serve("ideal", tmp_path)
    pages = []
    try:
        console.runtime.submit(SetTracking(True))
        for _ in range(4):
            p = browser.new_page()
            p.goto(f"http://127.0.0.1:{console.port}/")
            pages.append(p)
        for p in pages:
            p.wait_for_function("() => document.body && !document.body.innerText.includes('Connecting')",
                                timeout=60_000)
        assert wait_for(lambda: len(console.panels) == 4, 30.0)
        time.sleep(10.0)  # the loop meters summarise their recent window
        control = console.runtime.stats()["control"]
        print(f"\ncontrol loop with 4 browsers: {control.hz:.2f} Hz, p95 {control.p95_ms:.2f} ms, "
              f"overruns {control.overruns}")
        assert control.hz >= 0.95 * control.target_hz
        assert control.p95_ms < 0.5 * 1000.0 / control.target_hz
        assert console.runtime.pipeline.snapshot.tracking
    finally:
        for p in pages:
            p.close()
        console.stop()


def test_a_page_of_another_origin_cannot_connect(browser, tmp_path):
    """A real browser page served from another origin (another local port) opens a websocket to the console, as a
    cross-site hijacking page would: the handshake is refused and no tab appears."""
    import http.server
    import threading

    console = _serve("ideal", tmp_path)
    (tmp_path / "evil.html").write_text(
        f"<script>const ws = new WebSocket('ws://127.0.0.1:{console.port}', 'viser-v{viser.__version__}');"
        "ws.onopen = () => document.title = 'opened'; ws.onerror = () => document.title = 'refused';</script>"
    )
    handler = lambda *a, **k: http.server.SimpleHTTPRequestHandler(*a, directory=str(tmp_path), **k)  # noqa: E731
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        refused = console.gate.refused_handshakes
        page = browser.new_page()
        page.goto(f"http://127.0.0.1:{evil.server_address[1]}/evil.html")
        page.wait_for_function("() => document.title === 'refused' || document.title === 'opened'", timeout=30_000)
        assert page.title() == "refused"
        assert console.gate.refused_handshakes == refused + 1 and not console.panels
        page.close()
    finally:
        evil.shutdown()
        console.stop()


@pytest.mark.parametrize("key", ["Escape", "Space"])
def test_keyboard_estop_from_any_tab(browser, tmp_path, key):
    console = _serve("ideal", tmp_path)
    try:
        page, _ = _open(browser, console)
        console.runtime.submit(SetTracking(True))
        assert wait_for(lambda: console.runtime.snapshot.tracking, 5.0)
        page.mouse.click(700, 500)  # focus on the 3-D view, as an operator watching it would be
        page.keyboard.press(key)
        assert wait_for(lambda: console.session.latch.engaged, 3.0), f"{key} presses E-STOP"
        assert wait_for(lambda: console.runtime.snapshot.estopped and not console.runtime.snapshot.tracking, 3.0)
        page.close()
    finally:
        console.stop()
