"""Fixtures shared by the app tests: the default scene and a console served in-process on a free port."""

from __future__ import annotations

import pytest
from support import wait_for

from app.console import Console
from app.setup import build_setup
from core.scene import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene("paper_room")  # 21 x 21 cells of 0.3 m, origin (0, 0)


def ideal_setup(s):
    """A set-up factory for consoles: the simulated base on simulated bearings."""
    return build_setup(s)


@pytest.fixture
def make_setup():
    return ideal_setup


@pytest.fixture
def console(scene, tmp_path):
    """A console on ideal bearings, served on a free port, with its runtime running; files under tmp_path."""
    c = Console(scene, ideal_setup, port=0, save_dir=tmp_path, runs_dir=tmp_path / "runs")
    c.start()
    assert wait_for(lambda: c.runtime.snapshot is not None, 3.0)
    yield c
    c.stop()
