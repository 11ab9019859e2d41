"""The robot's health on screen in a real headless Chromium: the status block turns amber, then red, as the simulated
base's battery is made low, and the odometry gauge goes red on a base whose odometry stops. Screenshots go to
``test-output/health_*.png``. Skips cleanly when Playwright or Chromium is missing."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from support import CHROMIUM, SCREENSHOTS, chromium_context, wait_for

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)", allow_module_level=True)

from app.console import Console  # noqa: E402
from app.console.status import LEVEL_COLOURS  # noqa: E402
from app.setup import build_setup  # noqa: E402
from core.health import Level  # noqa: E402
from core.scene import load_scene  # noqa: E402
from drivers.sim.robot import SimRobot  # noqa: E402


def _rgb(hex_colour: str) -> str:
    """How the browser reports a CSS colour: ``rgb(r, g, b)``."""
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))
    return f"rgb({r}, {g}, {b})"


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    sync_api.expect.set_options(timeout=30_000)
    console = Console(load_scene("paper_room"), build_setup, port=0, save_dir=tmp_path_factory.mktemp("scenes"),
                      runs_dir=tmp_path_factory.mktemp("runs"))
    console.start()
    try:
        with sync_api.sync_playwright() as p:
            context = chromium_context(p, tmp_path_factory.mktemp("chromium-profile"))
            tab = context.new_page()
            tab.goto(f"http://127.0.0.1:{console.port}/")
            tab.wait_for_function("() => document.body && !document.body.innerText.includes('Connecting')",
                                  timeout=30_000)
            yield tab, console
            context.close()
    finally:
        console.stop()


def _status_block(tab):
    return tab.locator("[data-health]").first


def _shows(tab, level: Level, text: str) -> None:
    block = _status_block(tab)
    sync_api.expect(block).to_have_attribute("data-health", level.name)
    sync_api.expect(block).to_contain_text(text)
    # Retried: the status block is re-rendered as the snapshots come, so any one element may be detached.
    sync_api.expect(block).to_have_css("border-left-color", _rgb(LEVEL_COLOURS[level][0]))


def test_the_status_turns_amber_then_red_on_a_low_battery_and_green_again(page) -> None:
    tab, console = page
    robot = console.runtime.setup.robot
    assert isinstance(robot, SimRobot)
    _shows(tab, Level.OK, "HEALTH OK")
    SCREENSHOTS.mkdir(exist_ok=True)
    tab.screenshot(path=str(SCREENSHOTS / "health_ok.png"))
    robot.set_battery(23.0)
    _shows(tab, Level.AMBER, "AMBER: battery 23.0 V")
    tab.screenshot(path=str(SCREENSHOTS / "health_amber.png"))
    robot.set_battery(21.4)
    _shows(tab, Level.RED, "RED: battery 21.4 V")
    tab.screenshot(path=str(SCREENSHOTS / "health_red.png"))
    robot.set_battery(25.0)
    _shows(tab, Level.OK, "HEALTH OK")


def test_odometry_that_stops_turns_its_gauge_red(page, monkeypatch) -> None:
    tab, console = page
    robot = console.runtime.setup.robot
    assert isinstance(robot, SimRobot)
    healthy = robot.status
    # A base whose odometry stopped 1.4 s ago and whose battery is getting low.
    monkeypatch.setattr(robot, "status", lambda: replace(healthy(), odometry_age_s=1.4, battery_v=23.1))
    assert wait_for(lambda: console.runtime.snapshot.health.odometry.level is Level.RED, 5.0)
    _shows(tab, Level.RED, "RED: odometry 1.4 s")
    sync_api.expect(_status_block(tab)).to_contain_text("battery 23.1 V")
    tab.screenshot(path=str(SCREENSHOTS / "health_odometry_red.png"))
    monkeypatch.undo()
    _shows(tab, Level.OK, "HEALTH OK")
