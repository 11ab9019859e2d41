"""Node processes on loopback (``viewpoint node ...``): the network watchdog with a real commander that goes
silent, and site isolation between processes."""

from __future__ import annotations

import threading
import time

import pytest
from support import wait_for
from zenoh_support import free_port, node, options, stop

from app.net.envelope import Message
from app.net.keys import Kind, Topic, key
from app.net.messages import RobotReport
from app.net.robot import WATCHDOG_S, RemoteRobot
from app.net.session import Bus
from core.messages import Command

pytest.importorskip("zenoh")
pytestmark = pytest.mark.wallclock

@pytest.mark.parametrize("robot", ["sim", "sim-rflex"])
def test_a_robot_node_stops_its_base_when_its_commander_goes_silent(robot: str) -> None:
    port = free_port()
    process = node("robot", "robot", port, (), "--sim-epoch", f"{time.time():.3f}", "--robot", robot)
    commander = Bus(options(free_port(), (port,)), "console")
    observer = Bus(options(free_port(), (port,)), "observer")
    reports: list[Message] = []
    first_watchdog = threading.Event()

    def on_status(message: Message) -> None:
        reports.append(message)
        report: RobotReport = message.body
        if report.watchdog and report.commander == "console":
            first_watchdog.set()

    try:
        observer.subscribe(key("lab", Kind.ROBOT, "robot", Topic.STATUS), RobotReport, on_status)
        remote = RemoteRobot(commander, "robot")
        assert wait_for(lambda: remote.status().link_ok, 30.0), stop(process)
        start = remote.pose()
        assert start is not None
        last_sent = 0.0
        for _ in range(20):  # 2 s of orders at 10 Hz
            remote.send(Command(0.3, 0.0, 0.0))
            last_sent = time.time()
            time.sleep(0.1)
        moved = remote.pose()
        assert moved is not None and moved.x != start.x
        assert not first_watchdog.is_set()
        commander.close()  # the commander goes silent
        assert first_watchdog.wait(5.0)
        stopped_at = next(m.stamp for m in reports if m.body.watchdog and m.body.commander == "console")
        # The node's status is published every 0.1 s after its watchdog fires; the rest is slack for a machine at
        # load average 20 (0.57 s measured on a quieter one; 1.08 s once with sim-rflex's real-time threads).
        assert WATCHDOG_S <= stopped_at - last_sent <= WATCHDOG_S + 0.1 + 0.9
    finally:
        observer.close()
        commander.close()
        err = stop(process)
    assert "robot node robot" in err


def test_a_node_of_another_site_on_the_same_ports_is_ignored() -> None:
    port = free_port()
    bus = Bus(options(port), "console")  # both nodes connect to it (peers do not route for each other)
    ours = node("robot", "robot", free_port(), (port,), "--sim-epoch", f"{time.time():.3f}")
    theirs = node("robot", "robot", free_port(), (port,), "--site", "elsewhere", "--sim-epoch", "0")
    try:
        remote = RemoteRobot(bus, "robot")
        assert wait_for(lambda: remote.status().link_ok, 30.0)
        heard: list[str] = []
        bus.subscribe("viewpoint/*/robot/*/status", RobotReport, lambda m: heard.append(m.key))
        wait_for(lambda: bus.rejected["bad MAC"] >= 5, 10.0)
        assert bus.rejected["bad MAC"] >= 5  # the other site's traffic reached us and was refused
        assert heard and all(k.startswith("viewpoint/lab/") for k in heard)
    finally:
        bus.close()
        stop(ours)
        stop(theirs)
