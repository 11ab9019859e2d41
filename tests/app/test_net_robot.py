"""The robot node and its twin (app/net/robot.py) on an in-memory bus with a fake wall clock: orders, odometry,
status, the network watchdog, one commander at a time, link loss."""

from __future__ import annotations

import math

import pytest
from zenoh_support import FakeClock, LocalHub

from app.net.envelope import Sealer, SiteKey
from app.net.keys import Kind, Topic, key
from app.net.messages import RobotOrder
from app.net.robot import LINK_TIMEOUT_S, WATCHDOG_S, RemoteRobot, RobotNode
from app.robots import RobotKind, make_robot, make_world
from core.messages import Command
from core.scene import load_scene


class Rig:
    """A simulated robot node and a RemoteRobot on one hub, stepped on one fake clock."""

    def __init__(self) -> None:
        self.clock = FakeClock()
        self.hub = LocalHub(self.clock)
        self.scene = load_scene("paper_room")
        self.world = make_world(RobotKind.SIM, self.scene)
        self.base, _ = make_robot(RobotKind.SIM, self.world, seed=0)
        self.epoch = self.clock.t
        self.node = RobotNode(self.hub.bus("robot"), "robot", self.base, scene=self.scene.name, world=self.world,
                              sim_epoch=self.epoch, clock=self.clock)
        self.remote = RemoteRobot(self.hub.bus("console"), "robot", clock=self.clock)

    def run(self, seconds: float, command: Command | None = None, dt: float = 0.02) -> None:
        """Tick the node (and send ``command`` every 0.1 s, if any) for ``seconds`` of the fake clock."""
        steps = round(seconds / dt)
        for k in range(steps):
            if command is not None and k % 5 == 0:
                self.remote.send(command)
            self.clock.t += dt
            self.node.tick()


def test_orders_move_the_base_and_odometry_and_status_come_back() -> None:
    rig = Rig()
    assert rig.remote.pose() is None and not rig.remote.status().link_ok
    start = rig.world.pose
    rig.run(2.0, Command(0.3, 0.0, 0.0))
    pose = rig.remote.pose()
    assert pose is not None
    travelled = math.hypot(pose.x - start.x, pose.y - start.y)
    assert travelled > 0.3  # 0.3 m/s for 2 s less the ramp up
    assert (pose.x, pose.y) == pytest.approx((rig.world.pose.x, rig.world.pose.y), abs=0.3 * 0.05 + 1e-9)
    status = rig.remote.status()
    assert status.link_ok and not rig.node.watchdog and rig.node.commander == "console"
    assert status.odometry_age_s is not None and status.odometry_age_s <= 0.05 + 1e-9


def test_the_watchdog_stops_the_base_half_a_second_after_the_last_order() -> None:
    rig = Rig()
    rig.run(2.0, Command(0.3, 0.0, 0.0))
    assert rig.world.command.v == 0.3
    rig.hub.cut.add("console")  # the commander goes silent (killed, or its link cut)
    last_order = rig.clock.t - 0.02 * 4  # the run sent its last order 4 ticks before its end
    rig.run(WATCHDOG_S - (rig.clock.t - last_order) - 0.02)
    assert not rig.node.watchdog and rig.world.command.v == 0.3
    rig.run(0.06)
    assert rig.node.watchdog and rig.world.command.v == 0.0
    rig.run(1.0)  # the base ramps down; the status reports it
    assert rig.world.v == 0.0
    report = rig.remote._report
    assert report is not None and report.watchdog and "watchdog" in report.status.message


def test_a_second_commander_is_refused_while_the_first_is_fresh_and_may_take_over_after() -> None:
    rig = Rig()
    other = RemoteRobot(rig.hub.bus("intruder"), "robot", clock=rig.clock)
    rig.run(0.5, Command(0.2, 0.0, 0.0))
    other.send(Command(-0.3, 0.0, 0.0))
    assert rig.node.refused == {"other commander": 1} and rig.world.command.v == 0.2
    rig.hub.cut.add("console")
    rig.run(WATCHDOG_S + 0.1)
    assert rig.node.watchdog
    other.send(Command(-0.3, 0.0, 0.0))
    assert rig.node.commander == "intruder" and rig.world.command.v == -0.3


def test_a_forged_or_bad_order_does_not_feed_the_watchdog() -> None:
    rig = Rig()
    rig.run(0.5, Command(0.2, 0.0, 0.0))
    command_key = key("lab", Kind.ROBOT, "robot", Topic.COMMAND)
    wrong = Sealer("lab", "console", SiteKey(b"a different site key, long enough"), clock=rig.clock)
    route = next(r for r in rig.hub.routes if r[0] == command_key)
    rig.hub.cut.add("console")
    for _ in range(40):  # forged orders every 20 ms: none counts
        rig.clock.t += 0.02
        route[3].open(command_key, wrong.seal(command_key, RobotOrder, RobotOrder(Command(0.2, 0.0, 0.0))),
                      RobotOrder)
        rig.node.tick()
    assert rig.node.watchdog and rig.world.command.v == 0.0
    assert route[3].rejected["bad MAC"] == 40


def test_a_non_finite_order_is_refused_by_the_envelope_and_an_out_of_range_one_latches_the_base() -> None:
    rig = Rig()
    rig.remote.send(Command(math.nan, 0.0, 0.0))
    assert rig.node.watchdog  # never reached the node
    rig.remote.send(Command(50.0, 0.0, 0.0))  # finite, so it reaches the base: the driver refuses it and latches
    rig.run(0.2)
    assert rig.world.command.v == 0.0 and rig.remote.status().fault.startswith("refused command")
    rig.remote.clear_fault()
    rig.run(0.2, Command(0.1, 0.0, 0.0))
    assert rig.remote.status().fault == "" and rig.world.command.v == 0.1


def test_the_link_is_lost_when_status_stops_and_recovers_when_it_returns() -> None:
    rig = Rig()
    rig.run(0.3, Command(0.1, 0.0, 0.0))
    assert rig.remote.status().link_ok
    rig.hub.cut.add("robot")
    rig.run(LINK_TIMEOUT_S + 0.05, Command(0.1, 0.0, 0.0))
    status = rig.remote.status()
    assert not status.link_ok and "no status for" in status.message
    rig.hub.cut.discard("robot")
    rig.run(0.2, Command(0.1, 0.0, 0.0))
    assert rig.remote.status().link_ok


def test_a_node_logs_what_it_refused(caplog: pytest.LogCaptureFixture) -> None:
    import threading

    from app.net.nodes import report_refusals

    rig = Rig()
    wrong = Sealer("lab", "console", SiteKey(b"a different site key, long enough"), clock=rig.clock)
    command_key = key("lab", Kind.ROBOT, "robot", Topic.COMMAND)
    route = next(r for r in rig.hub.routes if r[0] == command_key)
    for _ in range(3):
        route[3].open(command_key, wrong.seal(command_key, RobotOrder, RobotOrder(Command.stop(0.0))), RobotOrder)

    class Once(threading.Event):
        """Lets the reporter run one round, then stops it."""

        def __init__(self) -> None:
            super().__init__()
            self.rounds = 0

        def wait(self, timeout: float | None = None) -> bool:
            self.rounds += 1
            return self.rounds > 1

    with caplog.at_level("WARNING", logger="viewpoint.net"):
        report_refusals(rig.node.bus, Once())
    assert "refused 3 (bad MAC)" in caplog.text
