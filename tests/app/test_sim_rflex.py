"""The sim-rflex robot: the pipeline closed loop through the real rFLEX driver, a pty and the simulated base.

The paper scene runs 40 s in real time with ideal bearings and must meet the same criteria as with the direct
simulated robot (the subject stops at about 15 s, the simulated robot at about 18 s). At 25 s, once the robot has
settled, the serial device is unplugged for a second: the pipeline's RobotStatus must show LINK LOST, tracking must
end, and the driver must reconnect (within 4 s, well before the end). Separate short tests measure contact
against a wall and the times to rest after E-STOP and after a runtime freeze (the driver's watchdog).
"""

from __future__ import annotations

import dataclasses
import math
import time

import pytest

from app.headless import run_headless
from app.robots import RealTimePacer, SimRflexRobot, SimRflexWorld, make_robot, make_world
from core.errors import ViewpointError
from core.messages import Command
from core.scene import load_scene

# End to end on the wall clock: the closed loop runs in real time through the rFLEX driver, a pty, the sim base.
pytestmark = pytest.mark.wallclock

DURATION_S = 40.0
UNPLUG_AT_S = 25.0
UNPLUG_FOR_S = 1.0


def _run_closed_loop(scene_name: str = "paper_room", seed: int = 0) -> dict:
    """``run_headless`` on sim-rflex (paced to real time), unplugging the serial device once, mid-run."""
    unplugged_wall = link_lost_wall = link_back_wall = None
    lost_message = ""
    tracking_after_loss: list[bool] = []
    odometry_errors: list[float] = []
    truth_gaps: list[float] = []
    reconnects = 0

    def observe(pipeline, world) -> None:
        nonlocal unplugged_wall, link_lost_wall, link_back_wall, lost_message, reconnects
        robot = pipeline.robot
        assert isinstance(robot, SimRflexRobot) and isinstance(world, SimRflexWorld)
        now = pipeline.snapshot.stamp
        if unplugged_wall is None and now >= UNPLUG_AT_S:
            robot.base.unplug(UNPLUG_FOR_S)
            unplugged_wall = time.monotonic()
        status = pipeline.snapshot.robot_status
        if unplugged_wall is not None and link_lost_wall is None and not status.link_ok:
            link_lost_wall, lost_message = time.monotonic(), status.message
        if link_lost_wall is not None:
            tracking_after_loss.append(pipeline.tracking)
            if link_back_wall is None and status.link_ok:
                link_back_wall = time.monotonic()
        odom = robot.pose()
        if odom is not None:
            odometry_errors.append(math.hypot(odom.x - world.pose.x, odom.y - world.pose.y))
        truth = robot.base.true_pose()
        truth_gaps.append(math.hypot(truth.x - world.pose.x, truth.y - world.pose.y))
        reconnects = robot.driver.stats().reconnects

    summary = run_headless(load_scene(scene_name), duration=DURATION_S, seed=seed, progress=False,
                           observations="ideal", robot="sim-rflex", on_cycle=observe)
    assert unplugged_wall is not None
    return summary | {
        "link_lost_after_s": None if link_lost_wall is None else link_lost_wall - unplugged_wall,
        "link_back_after_replug_s": (None if link_back_wall is None
                                     else link_back_wall - (unplugged_wall + UNPLUG_FOR_S)),
        "lost_message": lost_message,
        "tracking_after_loss": tracking_after_loss,
        "reconnects": reconnects,
        "odometry_error_max_m": max(odometry_errors),
        # The world copies the base's pose every physics step; a control cycle sees at most one step of motion.
        "truth_vs_world_m": max(truth_gaps),
    }


@pytest.fixture(scope="module")
def run() -> dict:
    return _run_closed_loop()


def test_paper_room_through_the_pty_meets_the_criteria(run: dict) -> None:
    print(f"\nsim-rflex paper_room: collisions {run['collisions']}, visible {run['visible_fraction']}, "
          f"percentile {run['final_kappa_percentile']}, distance {run['distance_m']} m, "
          f"min clearance {run['min_clearance_m']} m, odometry error max {run['odometry_error_max_m'] * 100:.1f} cm")
    assert run["subject_stops_at_s"] < DURATION_S - 20.0
    assert run["collisions"] == 0
    assert run["min_clearance_m"] > 0.0
    assert run["visible_fraction"] >= 0.95
    assert run["final_kappa_percentile"] <= 0.10
    assert run["distance_m"] > 1.0, "the robot must have moved through the link"
    # The base moves on its own (wall-clock) thread between the world's copies of its pose, one physics step apart;
    # on two loaded cores a copy can come a few tens of ms late. A mirror that drifted would be off by metres.
    max_speed = load_scene("paper_room").robot.max_speed
    assert run["truth_vs_world_m"] < max_speed * 0.1, "the world's ground truth follows the base's true pose"
    # Odometry through the link lags the truth by at most one report period (0.1 s) of motion.
    assert run["odometry_error_max_m"] < 0.1


def test_unplugging_the_port_mid_run_shows_link_lost_and_reconnects(run: dict) -> None:
    print(f"\nunplug mid-run: LINK LOST in RobotStatus after {run['link_lost_after_s'] * 1e3:.0f} ms, link back "
          f"{run['link_back_after_replug_s']:.2f} s after the replug ({run['lost_message']!r})")
    assert run["link_lost_after_s"] is not None and run["link_lost_after_s"] < 1.0
    assert run["lost_message"].startswith("LINK LOST")
    assert run["link_back_after_replug_s"] is not None and run["link_back_after_replug_s"] < 4.0
    assert run["reconnects"] >= 1
    # A lost link ends tracking: after the reconnect the base must not drive off until the operator says so.
    assert run["tracking_after_loss"] and not any(run["tracking_after_loss"])


def _driving_robot(v: float, omega: float, until_s: float = 1.5):
    """A sim-rflex robot on the paper room driven at (v, omega) for ``until_s`` (s); returns it and its world."""
    scene = load_scene("paper_room")
    # In the open middle of the room, facing east: nothing within reach of the drive.
    scene = dataclasses.replace(scene, robot=dataclasses.replace(scene.robot, start=(2.4, 3.3), yaw=0.0))
    world = make_world("sim-rflex", scene)
    robot, close = make_robot("sim-rflex", world, seed=0)
    assert isinstance(robot, SimRflexRobot)
    start = time.monotonic()
    while time.monotonic() - start < until_s:
        robot.send(Command(v, omega, time.monotonic()))
        time.sleep(0.1)
    return robot, world, close


def _time_to_rest(robot: SimRflexRobot, since: float) -> float:
    while robot.base.velocity() != (0.0, 0.0):
        assert time.monotonic() - since < 3.0, "the base did not stop"
        time.sleep(0.002)
    return time.monotonic() - since


@pytest.mark.parametrize("v, omega", [(0.6, 0.0), (0.0, 1.2)], ids=["driving", "turning"])
def test_times_to_rest_after_estop_and_after_a_freeze(v: float, omega: float) -> None:
    robot, _, close = _driving_robot(v, omega)
    try:
        config = robot.driver.config
        assert robot.base.velocity() == pytest.approx((v, omega), abs=1e-4)
        # E-STOP: the pipeline sends zero at once (and every cycle after).
        estop = time.monotonic()
        robot.send(Command.stop(estop))
        estop_rest = _time_to_rest(robot, estop)
        # Freeze: the runtime's last command was a drive command; nothing follows.
        start = time.monotonic()
        while robot.base.velocity() != pytest.approx((v, omega), abs=1e-4):
            assert time.monotonic() - start < 3.0
            robot.send(Command(v, omega, time.monotonic()))
            time.sleep(0.1)
        robot.send(Command(v, omega, time.monotonic()))
        frozen = time.monotonic()
        freeze_rest = _time_to_rest(robot, frozen)
    finally:
        close()
    ramp = v / config.stop_trans_acc_mps2 + omega / config.stop_rot_acc_rps2
    driving_ramp = v / config.trans_acc_mps2 + omega / config.rot_acc_rps2
    print(f"\n{v} m/s, {omega} rad/s: at rest {estop_rest:.3f} s after E-STOP, {freeze_rest:.3f} s after the last "
          f"command of a frozen runtime (stop ramp {ramp:.3f} s; at the driving accelerations {driving_ramp:.3f} s)")
    # The stop ramps at the stop accelerations, after one watchdog wake-up (<= 40 ms, the send pacing) for E-STOP
    # and after the 0.5 s command timeout for a freeze.
    assert ramp < driving_ramp
    assert estop_rest <= ramp + 0.1
    assert 0.5 + ramp - 0.02 <= freeze_rest <= 0.5 + ramp + 0.1


def test_contact_with_a_wall_is_enforced_and_counted() -> None:
    """Reversing into the bottom wall: the base halts at the wall, the world counts the bump, nothing penetrates."""
    world = make_world("sim-rflex", load_scene("paper_room"))
    robot, close = make_robot("sim-rflex", world, seed=0)
    pace = RealTimePacer()
    bumped_steps = 0
    try:
        assert isinstance(robot, SimRflexRobot)
        for k in range(150):  # 3 s at 50 Hz; the wall is 0.585 m behind the robot
            now = k * 0.02
            pace(now)
            if k % 5 == 0:
                robot.send(Command(-0.4, 0.0, time.monotonic()))
            world.step(0.02)
            bumped_steps += world.state().bumped
        assert robot.base.bumps() > 0
        assert bumped_steps > 0 and world.bumps > 0
        assert world.clearance() >= 0.0
        half_length = world.scene.robot.footprint[0] / 2
        assert world.pose.y == pytest.approx(half_length, abs=0.01)
        # Backing away from the contact is allowed.
        for k in range(150, 200):
            pace(k * 0.02)
            if k % 5 == 0:
                robot.send(Command(0.3, 0.0, time.monotonic()))
            world.step(0.02)
        assert world.pose.y > half_length + 0.05
    finally:
        close()


def test_make_robot_kinds() -> None:
    scene = load_scene("paper_room")
    world = make_world("sim", scene)
    robot, close = make_robot("sim", world, seed=0)
    assert robot.pose() == world.pose
    close()
    with pytest.raises(TypeError, match="make_world"):
        make_robot("sim-rflex", world, seed=0)
    with pytest.raises(ViewpointError, match="--robot rflex: unknown"):  # the one error family, one line
        make_world("rflex", scene)
