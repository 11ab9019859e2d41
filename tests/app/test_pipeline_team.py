"""The one pipeline with many observers: two_teams' two stationary cameras and two robots, on a simulated clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.observations import Observations
from app.pipeline import EStop, ObserverKind, Pipeline, ResetEStop, SetTracking, Teleop
from app.setup import SetupOptions, build_setup
from core.compose import Leaf
from core.fusion import information_shares
from core.messages import Command
from core.scene import load_scene

SCENE = load_scene("two_teams")


class TeamRig:
    """A pipeline on the set-up factory's team (a simulated world per robot), stepped by hand: 10 Hz / 50 Hz."""

    def __init__(self, scene=SCENE):
        self.setup = build_setup(scene, SetupOptions())
        s = self.setup
        self.pipeline = Pipeline(scene, s.robot, s.bearings, truth=s.truth, on_map_changed=s.map_changed,
                                 extra_robots=s.extra_robots, views=s.views)
        self.t = 0.0

    def cycle(self):
        p = self.pipeline
        p.sense(self.t)
        p.plan(self.t)
        p.control(self.t, 0.1)
        for _ in range(5):
            for world in self.setup.worlds:
                world.step(0.02)
        self.t += 0.1
        return p.snapshot

    def close(self):
        self.setup.close()


@pytest.fixture
def rig():
    r = TeamRig()
    yield r
    r.close()


def test_every_observer_is_in_the_snapshot_with_its_bearing_sigma_and_share(rig):
    shared = 0
    for _ in range(60):
        snap = rig.cycle()
        assert [o.name for o in snap.observers] == [c.name for c in SCENE.cameras] + [r.name for r in SCENE.robots]
        assert [o.kind for o in snap.observers] == [ObserverKind.CAMERA] * 2 + [ObserverKind.ROBOT] * 2
        assert [r.name for r in snap.robots] == [r.name for r in SCENE.robots]
        assert all(o.view is None for o in snap.observers)  # simulated bearings: no image
        if snap.estimate is None or snap.estimate.position is None:
            continue
        present = [o for o in snap.observers if o.bearing is not None]
        if any(o.share is None for o in snap.observers):
            continue
        shared += 1
        # Independently: the shares of the observers that have a bearing, at the estimate; 0 for the others.
        reference = information_shares([o.position for o in present], snap.estimate.position,
                                       [o.sigma for o in present])
        assert np.allclose([o.share for o in present], reference)
        assert all(o.share == 0.0 for o in snap.observers if o.bearing is None)
        assert math.isclose(sum(o.share for o in snap.observers), 1.0)
    assert shared > 30
    # Both robots were planned for and commanded from the one loop.
    assert all(r.viewpoint is not None for r in snap.robots)
    assert snap.robots[0].command == snap.command and snap.robots[0].pose == snap.pose


def moving(rig, seconds=8.0):
    """Run until both robots have been commanded forward at once (tracking)."""
    for _ in range(int(seconds * 10)):
        snap = rig.cycle()
        if all(abs(r.command.v) > 0.05 for r in snap.robots):
            return snap
    raise AssertionError("the team never drove both robots")


def test_estop_stops_every_robot_in_the_next_cycle_and_holds_them(rig):
    moving(rig)
    rig.pipeline.submit(EStop())
    for _ in range(5):
        snap = rig.cycle()
        assert snap.estopped
        for state, world in zip(snap.robots, rig.setup.worlds, strict=True):
            assert state.command == Command.stop(state.command.stamp) and state.decision.leaf is Leaf.HOLD
            assert (world.command.v, world.command.omega) == (0.0, 0.0)  # what each base was sent
    rig.pipeline.submit(SetTracking(True))  # refused while latched
    assert not rig.cycle().tracking


def test_a_fault_of_the_second_robot_stops_the_first_too(rig):
    moving(rig)
    second = rig.setup.extra_robots[0]
    second.send(Command(99.0, 0.0, rig.t))  # the driver refuses it and latches a fault
    snap = rig.cycle()
    assert snap.estopped and "atrv_east" in snap.estop.reason
    assert all(r.command.v == 0.0 for r in snap.robots)
    rig.pipeline.submit(ResetEStop())
    assert not rig.cycle().estopped and not any(r.status.fault for r in rig.cycle().robots)


def test_hand_drive_moves_the_first_robot_and_stops_the_others(rig):
    moving(rig)
    for _ in range(30):
        rig.pipeline.submit(Teleop(0.2, 0.0))
        snap = rig.cycle()
    assert snap.teleop and not snap.tracking
    assert snap.robots[0].command.v == 0.2
    assert snap.robots[1].command.v == 0.0 and rig.setup.worlds[1].v == pytest.approx(0.0, abs=1e-9)


def test_vision_on_a_team_scene_runs_simulated_bearings_and_says_so():
    # The CLI's default is vision: a team scene still runs (the console and headless show the note).
    setup = build_setup(SCENE, SetupOptions(observations=Observations.VISION))
    try:
        assert setup.observations is Observations.SIMULATED and setup.vision is None and len(setup.robots) == 2
        assert len(setup.notes) == 1 and "two_teams" in setup.notes[0] and "simulated" in setup.notes[0]
    finally:
        setup.close()
    pair = build_setup(load_scene("paper_room"), SetupOptions(observations=Observations.SIMULATED))
    try:
        assert pair.notes == ()
    finally:
        pair.close()


def test_the_single_pair_snapshot_has_two_observers_each_with_half_the_information():
    # Two observers each pin the direction the other cannot: each holds exactly 1/2 (core.fusion).
    scene = load_scene("paper_room")
    r = TeamRig(scene)
    try:
        halves = 0
        for _ in range(40):
            snap = r.cycle()
            assert [o.kind for o in snap.observers] == [ObserverKind.CAMERA, ObserverKind.ROBOT]
            assert len(snap.robots) == 1
            if all(o.share is not None and o.bearing is not None for o in snap.observers):
                assert [o.share for o in snap.observers] == pytest.approx([0.5, 0.5])
                halves += 1
        assert halves > 20
    finally:
        r.close()


def test_a_pipeline_given_the_wrong_number_of_robots_says_so():
    setup = build_setup(SCENE, SetupOptions())
    try:
        with pytest.raises(ValueError, match="2 robots"):
            Pipeline(SCENE, setup.robot, setup.bearings)
    finally:
        setup.close()


def test_headless_adds_the_team_figures_only_for_a_team_scene():
    from app.headless import run_headless

    team = run_headless(SCENE, duration=2.0, progress=False, observations=Observations.SIMULATED)
    assert team["team"]["robots"] == [r.name for r in SCENE.robots] and team["team"]["collisions"] == 0
    single = run_headless(load_scene("paper_room"), duration=2.0, progress=False,
                          observations=Observations.SIMULATED)
    assert "team" not in single and single.keys() == team.keys() - {"team"}
