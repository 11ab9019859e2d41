"""A team scene in the console, in headless Chromium: two_teams' two stationary cameras and two robots.

Shows: every observer is drawn (both cameras and both robots are scene nodes) and listed with its share of the
information; Start tracking drives both robots through the one pipeline and E-STOP stops both; the simulated bearings
say they have no camera views. Screenshot: ``test-output/console_team.png``.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from support import CHROMIUM, SCREENSHOTS, chromium_context
from support import wait_for as _wait_for

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)", allow_module_level=True)

from app.console import Console  # noqa: E402
from app.setup import SetupOptions, build_setup  # noqa: E402
from core.scene import load_scene  # noqa: E402

SCENE = load_scene("two_teams")


def wait_for(predicate, timeout: float = 10.0, step: float = 0.05) -> bool:
    return _wait_for(predicate, timeout, step)


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("team")
    c = Console(SCENE, lambda s: build_setup(s, SetupOptions()), port=0, save_dir=tmp, runs_dir=tmp / "runs")
    c.start()
    yield c
    c.stop()


@pytest.fixture(scope="module")
def page(tmp_path_factory, console):
    sync_api.expect.set_options(timeout=30_000)
    with sync_api.sync_playwright() as p:
        context = chromium_context(p, tmp_path_factory.mktemp("chromium-profile"))
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{console.port}/")
        page.wait_for_function("() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/ground']",
                               timeout=30_000)
        yield page
        context.close()


def test_every_camera_and_robot_is_drawn_and_listed_with_its_share(page, console):
    for node in ("/world/camera", f"/team/cameras/{SCENE.cameras[1].name}", "/robot",
                 f"/team/robots/{SCENE.robots[1].name}"):
        page.wait_for_function(f"() => window.__viserMutable.nodeRefFromName['{node}']", timeout=30_000)
    sync_api.expect(page.get_by_text("share of information")).to_be_visible()
    for observer in (*SCENE.cameras, *SCENE.robots):
        sync_api.expect(page.locator("td", has_text=observer.name).first).to_be_visible()
    # Shares appear once the cameras fix the person (the stationary cameras see them from the start).
    assert wait_for(lambda: any(o.share for o in console.runtime.snapshot.observers), 20.0)
    sync_api.expect(page.get_by_text("%", exact=False).first).to_be_visible()
    sync_api.expect(page.get_by_text("simulated bearings (no images)", exact=False)).to_be_visible()


def test_start_drives_both_robots_and_estop_stops_both(page, console):
    worlds = console.runtime.setup.worlds
    assert len(worlds) == 2
    starts = [(w.pose.x, w.pose.y) for w in worlds]
    page.get_by_role("button", name="Start tracking").click()
    def both_moved() -> bool:
        return all(math.dist((w.pose.x, w.pose.y), s) > 0.1 for w, s in zip(worlds, starts, strict=True))

    assert wait_for(both_moved, 40.0), "both robots move"
    page.wait_for_timeout(1500)
    SCREENSHOTS.mkdir(exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "console_team.png"))
    page.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: console.runtime.snapshot.estopped, 3.0)
    snap = console.runtime.snapshot
    assert all((r.command.v, r.command.omega) == (0.0, 0.0) for r in snap.robots) and len(snap.robots) == 2
    assert wait_for(lambda: all(abs(w.v) < 1e-6 and abs(w.omega) < 1e-6 for w in worlds), 3.0), "both at rest"
    sync_api.expect(page.get_by_text("E-STOPPED", exact=True)).to_be_visible()
