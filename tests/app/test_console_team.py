"""The console view with a team, without a browser: loading a team scene draws its other observers under /team and
loading a single scene removes them; a team snapshot's rays are one per observer that sees, faded by its share."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.console import Console
from app.console.app import RAY_NO_SHARE, observer_rays
from app.console.status import OBSERVER_COLOURS, observers_html
from app.pipeline import ObserverKind, ObserverState
from app.setup import build_setup
from core.messages import TargetEstimate, TargetState
from core.scene import load_scene

TEAM = load_scene("two_teams")


@pytest.fixture
def view(tmp_path):
    c = Console(load_scene("paper_room"), build_setup, port=0, save_dir=tmp_path, runs_dir=tmp_path / "runs")
    yield c
    c.stop()


def test_loading_a_team_scene_runs_every_robot_and_draws_the_others_and_a_single_scene_removes_them(view):
    assert view.team_frames == {}
    assert view.load_scene(None, "two_teams")
    assert len(view.runtime.pipeline.robots) == 2 and len(view.runtime.setup.worlds) == 2
    assert set(view.team_frames) == {TEAM.robots[1].name}
    assert view.load_scene(None, "paper_room")
    assert view.team_frames == {} and len(view.runtime.pipeline.robots) == 1


def _observer(name, kind, xy, share, seen=True):
    return ObserverState(name, kind, xy, 0.1 if seen else None, 0.02, share, None)


def test_rays_are_drawn_for_observers_that_see_and_fade_with_their_share():
    estimate = TargetEstimate((5.0, 5.0), 1.0, TargetState.OK)
    observers = (
        _observer("a", ObserverKind.CAMERA, (3.0, 0.5), 0.6),
        _observer("b", ObserverKind.CAMERA, (6.0, 0.5), 0.0, seen=False),  # no bearing: no ray
        _observer("c", ObserverKind.ROBOT, (8.0, 6.0), 0.3),
        _observer("d", ObserverKind.ROBOT, (2.0, 6.0), 0.1),
    )

    class Snap:
        pass

    snap = Snap()
    snap.estimate, snap.observers, snap.pose, snap.robots = estimate, observers, None, ()
    points, colours = observer_rays(snap, TEAM)
    assert points.shape == (3, 2, 3) and colours.shape == (3, 2, 3)
    assert np.allclose(points[:, 0, :2], [(3.0, 0.5), (8.0, 6.0), (2.0, 6.0)])
    assert np.allclose(points[:, 1, :2], (5.0, 5.0))
    # The largest share is the observer's full colour; the others lie nearer the no-share grey, in share order.
    assert tuple(colours[0, 0]) == tuple(int(OBSERVER_COLOURS[ObserverKind.CAMERA][i:i + 2], 16) for i in (1, 3, 5))
    fade = [np.linalg.norm(c[0] - RAY_NO_SHARE) for c in colours.astype(float)]
    assert fade[0] > 0 and fade[1] > fade[2] > 0
    snap.estimate = replace(estimate, position=None)
    assert observer_rays(snap, TEAM) is None
    html = observers_html(snap)
    for name in "abcd":
        assert f"> {name}</td>" in html
    assert "60%" in html and "no fix" not in html
