"""Operator commands through the pipeline: E-STOP, tracking, teleop, settings and map edits, on a simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from app.pipeline import ChangeSettings, EditCells, EStop, Pipeline, ResetEStop, SetTracking, Teleop
from core.compose import Leaf
from core.scene import Ordering, load_scene
from drivers.sim.observations import SimulatedBearings
from drivers.sim.robot import SimRobot
from drivers.sim.world import SimWorld


class Rig:
    """A pipeline on a simulated world, stepped by hand at 10 Hz control / 50 Hz physics."""

    def __init__(self, name="paper_room"):
        self.scene = load_scene(name)
        self.world = SimWorld(self.scene)
        self.pipeline = Pipeline(
            self.scene,
            SimRobot(self.world),
            SimulatedBearings(self.world, 0.0, np.random.default_rng(0)),
            truth=self.world.subject_position,
            on_map_changed=lambda occ: setattr(self.world, "occupied", occ.copy()),
        )
        self.t = 0.0

    def cycle(self, plan=True):
        p = self.pipeline
        p.sense(self.t)
        if plan:
            p.plan(self.t)
        out = p.control(self.t, 0.1)
        for _ in range(5):
            self.world.step(0.02)
        self.t += 0.1
        return out

    def run(self, seconds):
        out = None
        for _ in range(int(round(seconds * 10))):
            out = self.cycle()
        return out


def test_tracking_moves_the_robot_and_estop_stops_within_one_cycle():
    rig = Rig()
    fastest = 0.0
    for _ in range(30):
        rig.cycle()
        fastest = max(fastest, rig.world.v)
    assert fastest > 0.2, "tracking should have the robot moving"
    rig.pipeline.submit(EStop())
    out = rig.cycle()
    assert out.command.v == 0.0 and out.command.omega == 0.0  # no rate limit on an E-STOP
    assert out.decision.leaf is Leaf.HOLD and rig.pipeline.snapshot.estopped
    rig.pipeline.submit(SetTracking(True))  # tracking cannot resume without a reset
    assert rig.run(1.0).command.v == 0.0
    rig.pipeline.submit(ResetEStop())
    rig.pipeline.submit(SetTracking(True))
    rig.run(1.5)
    assert abs(rig.pipeline.output.command.v) > 0.0


def test_stop_tracking_decelerates_and_holds():
    rig = Rig()
    rig.run(3.0)
    v0 = rig.pipeline.output.command.v
    rig.pipeline.submit(SetTracking(False))
    out = rig.cycle()
    assert out.decision.leaf is Leaf.HOLD
    assert abs(out.command.v) == pytest.approx(max(abs(v0) - 0.07, 0.0), abs=1e-9)
    assert rig.run(2.0).command.v == 0.0


def test_no_estimate_means_no_target():
    rig = Rig()
    out = rig.pipeline.control(0.0, 0.1)  # before any sensing
    assert out.decision.leaf is Leaf.NO_TARGET and out.command.v == 0.0


def test_teleop_drives_and_release_stops():
    rig = Rig()
    rig.pipeline.submit(Teleop(0.3, 0.0))
    out = rig.cycle()
    assert out.command.v == 0.3 and not rig.pipeline.tracking
    rig.pipeline.submit(Teleop(0.0, 0.0))
    out = rig.cycle()
    assert out.decision.leaf is Leaf.HOLD


def test_settings_change_the_ordering_and_the_tree():
    rig = Rig()
    rig.run(1.0)
    rig.pipeline.submit(ChangeSettings((("ordering", Ordering.PRECISION_ONLY), ("precision_goals", 3))))
    out = rig.run(0.5)
    assert rig.pipeline.settings.ordering is Ordering.PRECISION_ONLY
    assert rig.pipeline.latest_plan.ordering is Ordering.PRECISION_ONLY
    assert out.decision.leaf in {Leaf.RUNNING, Leaf.CONVERGED, Leaf.BLOCKED}


def test_edited_cells_reach_the_plan_and_the_world():
    rig = Rig()
    rig.run(0.5)
    before = rig.pipeline.latest_plan.cspace.sum()
    cells = tuple((ix, 14) for ix in range(8, 13))  # free cells across the middle of the room
    assert not any(rig.world.occupied[iy, ix] for ix, iy in cells)
    rig.pipeline.submit(EditCells(cells, True))
    rig.run(0.5)
    plan = rig.pipeline.latest_plan
    assert all(rig.world.occupied[iy, ix] for ix, iy in cells)
    assert plan.cspace.sum() > before
    rig.pipeline.submit(EditCells(cells, False))
    rig.run(0.5)
    assert rig.pipeline.latest_plan.cspace.sum() == before


# ---- safety: the latch, validated settings, the last check before the robot, the event log


def test_a_reset_queued_before_a_second_estop_does_not_release_it():
    rig = Rig()
    p = rig.pipeline
    p.submit(EStop())
    first = p.latch.state
    p.submit(ResetEStop(first.serial))  # the operator's Reset, still queued...
    rig.cycle()
    assert not p.estopped
    p.submit(EStop())
    second = p.latch.state
    p.submit(ResetEStop(first.serial))  # ...a stale Reset for the first press, applied after the second press
    out = rig.cycle()
    assert p.estopped and p.latch.state == second and out.command.v == 0.0
    assert any("pressed again" in e["message"] for e in p.events.recent())


@pytest.mark.parametrize("key, value", [("c", float("nan")), ("c", float("inf")), ("c", 1e9), ("c", -0.5),
                                        ("c", "0.5"), ("c", True), ("precision_goals", 2.5), ("clearance", -1.0),
                                        ("control_rate_hz", 1e12), ("no_such_setting", 1.0), ("ordering", "sideways"),
                                        ("visibility_margin", 0.15), ("visibility_margin", 0.0)])
def test_invalid_settings_change_nothing_and_are_reported(key, value):
    # A visibility margin of half a cell (0.15 m on the paper room's 0.3 m cells) or less excludes nothing: refused.
    rig = Rig()
    p = rig.pipeline
    before = p.settings
    p.submit(ChangeSettings((("singular_band", 0.2), (key, value))))  # all or nothing
    rig.cycle()
    assert p.settings == before
    assert any(e["kind"] == "refused" and key in e["message"] for e in p.events.recent())


def test_a_settings_change_is_logged_old_to_new():
    rig = Rig()
    p = rig.pipeline
    p.submit(ChangeSettings((("c", 0.3),)))
    rig.cycle()
    assert p.settings.c == 0.3
    entry = next(e for e in p.events.recent() if e["kind"] == "settings")
    assert entry["key"] == "c" and entry["old"] == pytest.approx(0.6) and entry["new"] == 0.3


def test_a_bad_command_never_reaches_the_robot(monkeypatch):
    """Whatever the controller produces, the pipeline's last check stops the base and latches E-STOP."""
    from core.controller import ControlOutput
    from core.messages import Command

    rig = Rig()
    p = rig.pipeline
    sent = []
    monkeypatch.setattr(p.robot, "send", sent.append)
    monkeypatch.setattr(p.controller, "step", lambda *a, **k: ControlOutput(Command(float("nan"), 0.0, 0.0),
                                                                            _leaf_decision()))
    out = rig.cycle()
    assert sent[-1].v == 0.0 and sent[-1].omega == 0.0 and out.command.v == 0.0
    assert p.estopped and "command refused" in p.latch.state.reason
    assert any(e["kind"] == "fault" for e in p.events.recent())


def _leaf_decision():
    from core.compose import Decision

    return Decision(Leaf.RUNNING, (float("nan"), 0.0), None, float("nan"), "")


# ---- recovery: the stationary ray instead of a stale fix


def test_a_person_hidden_from_the_robot_is_looked_for_along_the_stationary_ray_not_at_the_stale_fix():
    # Visibility only, with the least margin there is (just over half a cell). At 20 s, with the robot holding its
    # vantage point, a panel is drawn across its line of sight, half-way to the person. Planning for the last fix,
    # which the robot's cell still "saw" a cycle ago, would report converged and the robot would never look again; it
    # must look along the stationary ray and be in sight again within 10 s.
    from core.visibility import line_of_sight

    rig = Rig()
    grid = rig.scene.grid
    least = 0.5 * grid.resolution + 0.01
    rig.pipeline.submit(ChangeSettings((("ordering", Ordering.VISIBILITY_ONLY), ("visibility_margin", least))))
    seen, aims = [], []
    for k in range(400):
        if k == 200:
            robot = np.array((rig.world.pose.x, rig.world.pose.y))
            person = np.array(rig.world.subject_position())
            middle, along = (robot + person) / 2, (person - robot) / np.linalg.norm(person - robot)
            across = np.array((-along[1], along[0]))
            panel = {grid.world_to_cell(tuple(middle + t * across)) for t in np.linspace(-0.6, 0.6, 25)}
            rig.pipeline.submit(EditCells(tuple(panel), True))
        rig.cycle()
        robot_xy = (rig.world.pose.x, rig.world.pose.y)
        seen.append(line_of_sight(rig.world.occupied, grid, robot_xy, rig.world.subject_position()))
        aims.append(rig.pipeline.aim.aim.value)
    assert all(seen[150:200]), "the robot should see the person before the panel"
    hidden_at = seen.index(False, 200)
    assert hidden_at <= 202 and "stationary ray" in aims[hidden_at:hidden_at + 30]
    back = seen.index(True, hidden_at)
    assert (back - hidden_at) / 10 < 10.0  # in sight again within 10 s
    assert sum(seen[-100:]) / 100 > 0.9


def test_the_snapshot_says_why_the_robot_is_still():
    from app.pipeline import Stillness, why_still

    rig = Rig()
    rig.pipeline.control(0.0, 0.1)
    assert why_still(rig.pipeline.snapshot) is Stillness.SEARCHING  # tracking, nothing sensed yet
    rig.run(2.0)
    assert why_still(rig.pipeline.snapshot) is None  # driving to its first vantage point
    rig.pipeline.submit(SetTracking(False))
    rig.run(1.0)
    assert why_still(rig.pipeline.snapshot) is Stillness.NOT_TRACKING
    rig.pipeline.submit(EStop())
    rig.cycle()
    assert why_still(rig.pipeline.snapshot) is Stillness.ESTOPPED
