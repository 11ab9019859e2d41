"""The console's status block colours itself by the robot's health: pure text and colour from a snapshot."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.console.status import LEVEL_COLOURS, gauge_text, health_html, health_summary, status_html
from app.pipeline import Snapshot
from core.health import DEFAULT_HEALTH_LIMITS, Gauge, Health, Level, assess
from core.messages import Command
from core.scene import PlannerSpec
from drivers.robot import RobotStatus


def _health(**overrides: object) -> Health:
    values: dict[str, object] = {"stamp": 5.0, "stationary_camera_age_s": 0.1, "mobile_camera_age_s": 0.1,
                                 "odometry_age_s": 0.05, "plan_age_s": 0.3, "fix_age_s": 0.0, "latency_s": 0.004,
                                 "link_ok": True, "battery_v": 25.1}
    values.update(overrides)
    return assess(DEFAULT_HEALTH_LIMITS, **values)  # type: ignore[arg-type]


def _snapshot(health: Health) -> Snapshot:
    return Snapshot(stamp=5.0, pose=None, estimate=None, plan=None, decision=None, command=Command.stop(5.0),
                    tracking=False, teleop=False, estop=None, robot_status=RobotStatus(link_ok=True),
                    settings=PlannerSpec(), occupied=np.zeros((2, 2), bool), map_version=0, health=health)


def _edge(text: str) -> str:
    match = re.search(r'border-left:4px solid (#[0-9a-f]{6})', text)
    assert match is not None
    return match.group(1)


def test_healthy_status_is_green_and_shows_every_gauge() -> None:
    text = status_html(_snapshot(_health()), {})
    assert 'data-health="OK"' in text and _edge(text) == LEVEL_COLOURS[Level.OK][0] and "HEALTH OK" in text
    for shown in ("stationary cam 0.1 s", "mobile cam 0.1 s", "odometry 0.1 s", "plan 0.3 s", "last fix 0.0 s",
                  "link 4 ms", "battery 25.1 V"):
        assert shown in text


def test_an_old_source_turns_the_status_amber_then_red() -> None:
    amber = status_html(_snapshot(_health(odometry_age_s=0.42)), {})
    assert 'data-health="AMBER"' in amber and _edge(amber) == LEVEL_COLOURS[Level.AMBER][0]
    assert "AMBER: odometry 0.4 s" in amber
    red = status_html(_snapshot(_health(odometry_age_s=1.5, mobile_camera_age_s=0.7)), {})
    assert 'data-health="RED"' in red and _edge(red) == LEVEL_COLOURS[Level.RED][0]
    assert "RED: odometry 1.5 s" in red and "mobile cam" not in health_summary(_health(
        odometry_age_s=1.5, mobile_camera_age_s=0.7))[1]


def test_the_badge_names_every_gauge_at_the_worst_level() -> None:
    level, text = health_summary(_health(link_ok=False, latency_s=0.9, battery_v=21.0, fix_age_s=3.0))
    assert level is Level.RED and text == "RED: link 900 ms, battery 21.0 V"


def test_each_gauge_chip_is_coloured_by_its_own_level() -> None:
    row = health_html(_health(battery_v=23.0, latency_s=0.7))
    amber_bg, red_bg = LEVEL_COLOURS[Level.AMBER][0], LEVEL_COLOURS[Level.RED][0]
    assert re.search(rf"background:{amber_bg}[^>]*>battery 23\.0 V<", row)
    assert re.search(rf"background:{red_bg}[^>]*>link 700 ms<", row)
    assert re.search(r"color:#556[^>]*>odometry 0\.1 s<", row)


@pytest.mark.parametrize(("name", "gauge", "text"), [
    ("plan", Gauge(None, Level.OK), "plan idle"),
    ("link", Gauge(None, Level.OK), "link n/a"),
    ("battery", Gauge(None, Level.OK), "battery –"),
    ("odometry", Gauge(math.nan, Level.RED), "odometry ?"),
    ("link", Gauge(math.inf, Level.RED), "link ?"),
    ("fix", Gauge(12.345, Level.RED), "last fix 12.3 s"),
])
def test_gauge_text_for_unmeasured_and_hostile_values(name: str, gauge: Gauge, text: str) -> None:
    assert gauge_text(name, gauge) == text


def test_the_default_snapshot_health_is_unmeasured_and_green() -> None:
    snap = replace(_snapshot(_health()), health=Health())
    text = status_html(snap, {})
    assert 'data-health="OK"' in text and "plan idle" in text and "link n/a" in text


@given(st.dictionaries(
    st.sampled_from(["stationary_camera_age_s", "mobile_camera_age_s", "odometry_age_s", "plan_age_s", "fix_age_s",
                     "latency_s", "battery_v"]),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True))), st.booleans())
def test_any_health_renders_with_the_colour_of_its_worst_gauge(values: dict, link_ok: bool) -> None:
    health = _health(link_ok=link_ok, **values)
    text = status_html(_snapshot(health), {})
    assert f'data-health="{health.level.name}"' in text and _edge(text) == LEVEL_COLOURS[health.level][0]
    assert "<script" not in text
