"""app.robots on a fake clock: the real-time pacer's sleeps and lag, and the simulated base's contact check (when it
may skip the exact clearance, and what it blocks)."""

from __future__ import annotations

import pytest

from app.robots import ROBOT_KINDS, RealTimePacer, WorldContact, make_world, pacer
from core.errors import ViewpointError
from core.messages import Pose2D
from core.scene import load_scene
from drivers.sim.world import SimWorld


class FakeTime:
    """A wall clock that only moves when slept on or advanced by hand (s)."""

    def __init__(self, start: float = 100.0) -> None:
        self.now = start
        self.slept: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def test_the_pacer_sleeps_until_the_wall_clock_reaches_simulated_time() -> None:
    fake = FakeTime()
    pace = RealTimePacer(fake.clock, fake.sleep)
    pace(5.0)  # the first call only anchors simulated 5 s to this wall instant
    fake.now += 0.2  # the loop's own work took 0.2 s of wall time
    pace(5.5)
    assert fake.slept == [pytest.approx(0.3)] and pace.max_lag_s == 0.0


def test_a_late_caller_is_not_slept_and_its_lag_is_kept() -> None:
    fake = FakeTime()
    pace = RealTimePacer(fake.clock, fake.sleep)
    pace(0.0)
    fake.now += 0.75  # a slow cycle: 0.75 s of wall time for 0.5 s simulated
    pace(0.5)
    fake.now += 0.01
    pace(0.6)  # still 0.16 s behind: no sleep, and the worst lag stays 0.25 s
    assert fake.slept == [] and pace.max_lag_s == pytest.approx(0.25)


def test_only_sim_rflex_is_paced_to_the_wall_clock() -> None:
    assert isinstance(pacer("sim-rflex"), RealTimePacer) and not isinstance(pacer("sim"), RealTimePacer)
    with pytest.raises(ViewpointError, match="--robot rflex: unknown"):
        pacer("rflex")
    assert ROBOT_KINDS == ("sim", "sim-rflex")


@pytest.fixture
def world() -> SimWorld:
    return make_world("sim", load_scene("paper_room"))


def _start(world: SimWorld) -> Pose2D:
    x, y = world.scene.robot.start
    return Pose2D(x, y, world.scene.robot.yaw)


def test_contact_checks_exactly_only_when_the_lower_bound_gets_close(world: SimWorld) -> None:
    fake = FakeTime()
    contact = WorldContact(world, fake.clock)
    start = _start(world)
    clear = world.clearance(start)
    assert clear > 2 * WorldContact.MARGIN_M  # the start is far enough from everything for the bound to help
    step = Pose2D(start.x + 0.001, start.y, start.yaw)
    assert not contact(start, step) and contact.exact_checks == 1  # no bound yet: exact
    moves = 0
    while contact.exact_checks == 1 and moves < 10_000:
        assert not contact(step, step)  # standing still: only the person's walk erodes the bound
        fake.now += 0.1
        moves += 1
    # The bound fell by the person's speed per second until it reached the margin: then one exact check.
    expected = (world.clearance(step) - WorldContact.MARGIN_M) / world.scene.subject.speed / 0.1
    assert contact.exact_checks == 2 and moves == pytest.approx(expected, abs=2)


def test_a_map_edit_forces_an_exact_check(world: SimWorld) -> None:
    contact = WorldContact(world, FakeTime().clock)
    start = _start(world)
    contact(start, start)
    contact(start, start)
    assert contact.exact_checks == 1
    world.occupied = world.occupied.copy()  # an edit replaces the array
    contact(start, start)
    assert contact.exact_checks == 2


def test_a_move_into_an_obstacle_is_blocked_and_backing_out_is_not(world: SimWorld) -> None:
    contact = WorldContact(world, FakeTime().clock)
    start = _start(world)
    box = next(ob.rect for ob in world.scene.obstacles if ob.rect is not None)
    inside = Pose2D((box[0] + box[2]) / 2, (box[1] + box[3]) / 2, start.yaw)
    assert world.clearance(inside) <= 0.0
    assert contact(start, inside)
    assert not contact(inside, start)
