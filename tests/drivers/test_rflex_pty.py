"""RflexRobot against the simulated base on a real pseudo-terminal, through real pyserial: start-up, driving,
status, sonar, line faults, LINK LOST and reconnect, the host watchdog and the base's own failsafe, shutdown; and
the latched faults: a refused command and a bumper contact stop the base and hold until ``clear_fault()``."""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable

import pytest
import serial

from core.angles import wrap_angle
from core.errors import LinkError
from core.messages import Command, Pose2D
from core.rflex_config import ATRV_MINI
from drivers.rflex.driver import RflexRobot
from drivers.rflex.framing import Frame
from drivers.rflex.protocol import DioOp, Port, brake, dio, odometry, velocity_commands
from drivers.rflex.sim_base import LOG_FRAMES, FaultConfig, SimRflexBase, SimRflexModel

# End to end on the wall clock: a real pty and pyserial between the driver's threads and the simulated base.
pytestmark = pytest.mark.wallclock

STARTUP_OPS = [(2, 34), (5, 0), (2, 10), (2, 12), (2, 7), (2, 7), (4, 0), (1, 1)]
SHUTDOWN_OPS = [(2, 7), (2, 7), (2, 11), (2, 10), (2, 34), (5, 0), (4, 0)]


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str) -> float:
    """Poll ``predicate`` every 5 ms; the seconds it took to become true. Fails the test on timeout."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout_s:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)
    return time.monotonic() - start


@pytest.fixture(autouse=True)
def no_leaks():
    """Every test must leave no rFLEX thread running and no file descriptor open."""
    fds = set(os.listdir("/proc/self/fd"))
    yield
    assert [t.name for t in threading.enumerate() if "rflex" in t.name] == []
    leaked = set(os.listdir("/proc/self/fd")) - fds
    assert not leaked, [os.readlink(f"/proc/self/fd/{fd}") for fd in leaked if os.path.exists(f"/proc/self/fd/{fd}")]


@pytest.fixture
def make_base(tmp_path):
    bases: list[SimRflexBase] = []

    def make(**options) -> SimRflexBase:
        base = SimRflexBase(link_path=tmp_path / f"ttyRFLEX{len(bases)}", **options).start()
        bases.append(base)
        return base

    yield make
    for base in bases:
        base.stop()


@pytest.fixture
def make_robot():
    robots: list[RflexRobot] = []

    def make(path: str, **options) -> RflexRobot:
        robot = RflexRobot(path, **options)
        robots.append(robot)
        assert robot.wait_link(2.0), robot.status()
        return robot

    yield make
    for robot in robots:
        robot.close()


# Timing margins: the machine running the tests may be loaded (other jobs), so thread wake-ups can be late by
# tens of milliseconds. Typical figures are printed; the asserts leave room for that jitter.
JITTER_S = 0.1


def drive_until(robot: RflexRobot, command: tuple[float, float], done: Callable[[Pose2D], bool],
                timeout_s: float = 6.0) -> float:
    """Send ``command`` at 50 Hz, as the runtime's control loop would, until ``done(pose)``; the last send time."""
    start = time.monotonic()
    last_send = -math.inf
    while True:
        pose = robot.pose()
        if pose is not None and done(pose):
            return last_send
        assert time.monotonic() - start < timeout_s, f"drive timed out at {pose}"
        robot.send(Command(command[0], command[1], time.monotonic()))
        last_send = time.monotonic()
        time.sleep(0.02)


def settle(robot: RflexRobot, base: SimRflexBase) -> None:
    """Command zero until the base is at rest and two more odometry periods have been reported."""
    wait_for(lambda: (robot.send(Command.stop(time.monotonic())), base.velocity() == (0.0, 0.0))[1], 3.0, "rest")
    time.sleep(0.25)


def forward_then_turn(robot: RflexRobot, base: SimRflexBase) -> None:
    drive_until(robot, (0.8, 0.0), lambda p: p.x >= 1.0)
    drive_until(robot, (0.0, 1.2), lambda p: p.yaw >= math.pi / 2 - 0.3)
    settle(robot, base)


def assert_pose_close(pose: Pose2D, truth: Pose2D, tol_m: float, tol_rad: float) -> None:
    assert math.hypot(pose.x - truth.x, pose.y - truth.y) < tol_m, (pose, truth)
    assert abs(wrap_angle(pose.yaw - truth.yaw)) < tol_rad, (pose, truth)


def ops(base: SimRflexBase) -> list[tuple[int, int]]:
    return [(f.port, f.opcode) for _, f in base.received()]


def test_startup_sequence_and_status(make_base, make_robot) -> None:
    base = make_base(battery_v=24.8)
    robot = make_robot(base.path)
    # The link is up at the first reply, which may come while the driver is still writing the start-up frames.
    wait_for(lambda: len(ops(base)) >= len(STARTUP_OPS), 1.0, "the start-up sequence")
    assert ops(base)[:len(STARTUP_OPS)] == STARTUP_OPS
    wait_for(lambda: robot.status().battery_v is not None, 1.0, "status")
    status = robot.status()
    assert status.link_ok and status.brake_on is False
    assert status.battery_v == pytest.approx(24.8)
    wait_for(lambda: robot.pose() is not None, 1.0, "pose")
    assert robot.pose() == Pose2D(0.0, 0.0, 0.0)


@pytest.mark.parametrize("escape_output", [True, False])
def test_drive_forward_one_metre_and_turn_matches_ground_truth(make_base, make_robot, escape_output) -> None:
    # Counters start near the int32 limit, so both wrap during the drive.
    base = make_base(escape_output=escape_output, initial_counters=(2**31 - 100_000, 2**31 - 20_000))
    robot = make_robot(base.path)
    forward_then_turn(robot, base)
    truth = base.true_pose()
    assert truth.x > 1.0 and truth.yaw > 1.0
    # The base integrates at 200 Hz, the driver sees 10 Hz counters and assumes constant curvature per period:
    # while braking out of the forward leg into the turn that costs a few millimetres.
    assert_pose_close(robot.pose(), truth, 0.005, 0.005)
    assert robot.stats().odometry_rejected == 0 and robot.stats().rejected_candidates == 0


def test_battery_and_brake_read_back(make_base, make_robot) -> None:
    base = make_base()
    robot = make_robot(base.path)
    wait_for(lambda: robot.status().brake_on is False, 1.0, "brake released")
    base.set_battery(23.4)
    robot.set_brake(True)
    wait_for(lambda: robot.status().brake_on is True, 1.0, "brake set")
    assert robot.status().battery_v == pytest.approx(23.4)
    drive_until(robot, (0.5, 0.0), lambda p: True)
    time.sleep(0.3)
    assert base.true_pose() == Pose2D(0.0, 0.0, 0.0)  # the brake holds it
    robot.set_brake(False)
    wait_for(lambda: robot.status().brake_on is False, 1.0, "brake released again")


def test_sonar_reports_arrive_in_metres(make_base, make_robot) -> None:
    def source(sonar_id: int, pose: Pose2D) -> float:
        return math.inf if sonar_id == 16 else 5.0 if sonar_id == 17 else 0.25 + 0.01 * sonar_id

    base = make_base(sonar_source=source)
    robot = make_robot(base.path)
    wait_for(lambda: len(robot.sonar()) == len(ATRV_MINI.sonar_ids), 2.0, "all sonar banks")
    ranges = robot.sonar()
    assert ranges[16] == math.inf  # no echo
    assert ranges[17] == pytest.approx(ATRV_MINI.sonar_max_range_m)  # clamped at raw 3000
    assert ranges[33] == pytest.approx(0.58, abs=1e-3)


def test_corrupted_bytes_and_dropped_frames_still_give_a_sane_pose(make_base, make_robot) -> None:
    base = make_base(seed=11, faults=FaultConfig(corrupt_rate=0.003, drop_rate=0.1))
    robot = make_robot(base.path)
    forward_then_turn(robot, base)
    stats = robot.stats()
    assert stats.rejected_candidates > 0 and base.injector.dropped > 0
    assert robot.status().link_ok
    # Counters are cumulative, so lost reports only delay motion; corrupt ones are rejected by the checksum, and a
    # large flip that slips through the XOR by the plausibility check. A small one that slips through skews one
    # 0.1 s step at most, hence the looser tolerance than on a clean line.
    pose, truth = robot.pose(), base.true_pose()
    assert_pose_close(pose, truth, 0.03, 0.03)
    print(f"\nfaults: {base.injector.frames} frames sent, {base.injector.dropped} dropped, "
          f"{base.injector.corrupted} corrupted; driver decoded {stats.frames}, rejected {stats.rejected_candidates} "
          f"candidates, {stats.odometry_rejected} odometry steps; pose error "
          f"{1000 * math.hypot(pose.x - truth.x, pose.y - truth.y):.1f} mm")


def test_silence_is_link_lost_the_driver_stops_commanding_and_reconnects(make_base, make_robot) -> None:
    base = make_base()
    robot = make_robot(base.path)
    drive_until(robot, (0.3, 0.0), lambda p: p.x > 0.1)
    base.silence(1.5)
    silenced = time.monotonic()
    detect = wait_for(lambda: (robot.send(Command(0.3, 0.0, time.monotonic())), not robot.status().link_ok)[1],
                      2.0, "LINK LOST")
    lost_at = time.monotonic()
    status = robot.status()
    assert status.message.startswith("LINK LOST") and base.path in status.message
    assert "\n" not in status.message
    assert 0.45 < detect < 0.6 + JITTER_S
    # Still sending as the runtime would; the driver must not forward it, so the base's failsafe stops it.
    while time.monotonic() < silenced + 1.5:
        robot.send(Command(0.3, 0.0, time.monotonic()))
        time.sleep(0.02)
    late = [cmd for t, cmd in base.motion_commands() if t > lost_at + 0.02 and cmd.magnitude != 0]
    assert late == []
    assert base.velocity() == (0.0, 0.0)
    reconnect = wait_for(lambda: (robot.send(Command(0.3, 0.0, time.monotonic())), robot.status().link_ok)[1],
                         3.0, "reconnect")
    print(f"\nsilence: LINK LOST after {detect:.2f} s, link back {reconnect:.2f} s after the base spoke again")
    drive_until(robot, (0.3, 0.0), lambda p: base.velocity()[0] >= 0.1)
    assert robot.stats().link_losses == 1


def test_port_closed_is_link_lost_then_reconnects_to_the_same_path(make_base, make_robot) -> None:
    base = make_base()
    robot = make_robot(base.path)
    drive_until(robot, (0.5, 0.0), lambda p: p.x > 0.3)
    settle(robot, base)
    before = base.true_pose()
    base.unplug(1.0)
    unplugged = time.monotonic()
    detect = wait_for(lambda: not robot.status().link_ok, 1.0, "LINK LOST")
    assert robot.status().message.startswith("LINK LOST")
    time.sleep(max(0.0, unplugged + 0.5 - time.monotonic()))
    assert not robot.status().link_ok  # the path is gone: reopen attempts fail and back off
    wait_for(lambda: robot.status().link_ok, 4.0, "reconnect")
    reconnect = time.monotonic() - (unplugged + 1.0)
    print(f"\nunplug: LINK LOST after {detect * 1000:.0f} ms, link back {reconnect:.2f} s after the replug")
    # Same base, same counters: the pose carries on.
    assert_pose_close(robot.pose(), before, 0.005, 0.005)
    drive_until(robot, (0.5, 0.0), lambda p: p.x > before.x + 0.2)
    assert robot.stats().reconnects >= 1


def test_host_watchdog_sends_zero_half_a_second_after_the_runtime_freezes(make_base, make_robot) -> None:
    base = make_base(failsafe_timeout_s=10.0)  # only the host watchdog can stop it here
    robot = make_robot(base.path)
    frozen_at = drive_until(robot, (0.3, 0.0), lambda p: p.x > 0.2)  # the runtime's last send()
    wait_for(lambda: base.velocity() == (0.0, 0.0), 2.0, "stop")
    stop_latency = time.monotonic() - frozen_at
    commands = base.motion_commands()
    first_zero = next(t for t, cmd in commands if t > frozen_at and cmd.axis == 0 and cmd.magnitude == 0)
    zero_latency = first_zero - frozen_at
    assert 0.5 <= zero_latency <= 0.5 + JITTER_S  # typically 0.500-0.505 s: the watchdog wakes at the deadline
    # Between the freeze and the zero, the watchdog kept re-sending the last command at about 10 Hz.
    resent = [t for t, cmd in commands if frozen_at < t < first_zero and cmd.axis == 0 and cmd.magnitude > 0]
    assert 3 <= len(resent) <= 7
    assert stop_latency <= zero_latency + 0.3 / ATRV_MINI.trans_acc_mps2 + 0.05
    print(f"\nfreeze: zero velocity sent after {zero_latency:.3f} s, base at rest after {stop_latency:.3f} s")


def test_base_failsafe_stops_it_when_the_host_dies(make_base) -> None:
    base = make_base(failsafe_timeout_s=0.5)
    host = serial.Serial(base.path, 115200, timeout=0.05)
    try:
        host.write(odometry(True, ATRV_MINI) + brake(False))
        for _ in range(8):  # a host driving at 0.3 m/s, then dying without a word
            host.write(b"".join(velocity_commands(0.3, 0.0, ATRV_MINI)))
            time.sleep(0.1)
        last_command = time.monotonic()
        assert base.velocity()[0] > 0.2
    finally:
        host.close()
    stopped = wait_for(lambda: base.velocity() == (0.0, 0.0), 2.0, "failsafe stop")
    assert 0.4 < stopped <= 0.5 + 0.3 / ATRV_MINI.trans_acc_mps2 + JITTER_S
    print(f"\nhost death: base at rest {time.monotonic() - last_command:.2f} s after the last command")


def test_cannot_open_port_is_a_one_line_link_error(tmp_path) -> None:
    missing = str(tmp_path / "ttyNOPE")
    with pytest.raises(LinkError) as info:
        RflexRobot(missing)
    assert missing in str(info.value) and "\n" not in str(info.value)


def test_close_sends_the_shutdown_sequence(make_base) -> None:
    base = make_base()
    robot = RflexRobot(base.path)
    assert robot.wait_link(2.0)
    robot.close()
    robot.close()  # idempotent
    wait_for(lambda: ops(base)[-len(SHUTDOWN_OPS):] == SHUTDOWN_OPS, 1.0, "the shutdown sequence at the base")
    assert base.brake_on()
    assert not robot.status().link_ok


# --- latched faults: refused commands and bumpers ---

FRONT = ATRV_MINI.bumper_panels[0][0]


def moving_commands_after(base: SimRflexBase, since: float) -> list:
    return [cmd for t, cmd in base.motion_commands() if t > since and cmd.magnitude != 0]


def keep_sending(robot: RflexRobot, v: float, seconds: float) -> None:
    """Send ``v`` at 50 Hz for ``seconds``, as the runtime's control loop would."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        robot.send(Command(v, 0.0, time.monotonic()))
        time.sleep(0.02)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300, 2.0 * ATRV_MINI.max_v_mps, "fast"], ids=repr)
def test_a_refused_command_stops_the_base_and_latches(make_base, make_robot, bad: float) -> None:
    """Before: ``min(max_v, nan)`` is max_v, so NaN drove the base at +1.3 m/s. Now it is a stop and a fault."""
    base = make_base()
    robot = make_robot(base.path)
    drive_until(robot, (0.5, 0.0), lambda p: p.x > 0.1)
    refused_at = time.monotonic()
    robot.send(Command(bad, 0.0, refused_at))
    wait_for(lambda: base.velocity() == (0.0, 0.0), 2.0, "the base at rest")
    fault = robot.status().fault
    assert fault.startswith("refused command") and "\n" not in fault
    assert moving_commands_after(base, refused_at + 0.05) == []  # nothing but stops since
    top = round(ATRV_MINI.max_v_mps * ATRV_MINI.ticks_per_m)
    assert all(cmd.magnitude < top for _, cmd in base.motion_commands())  # never full speed
    keep_sending(robot, 0.5, 0.4)  # valid commands are ignored while the fault holds
    assert moving_commands_after(base, refused_at + 0.05) == [] and robot.status().fault == fault
    robot.clear_fault()
    assert robot.status().fault == ""
    cleared_at = time.monotonic()
    drive_until(robot, (0.5, 0.0), lambda p: base.velocity()[0] > 0.1)
    assert moving_commands_after(base, cleared_at)


def test_bumper_contact_stops_at_once_latches_and_relatches_on_a_new_edge(make_base, make_robot) -> None:
    base = make_base()
    robot = make_robot(base.path)
    wait_for(lambda: robot.status().bumper is False, 1.0, "the first DIO report")
    drive_until(robot, (0.5, 0.0), lambda p: base.velocity()[0] > 0.45)
    pressed_at = time.monotonic()
    base.set_bumper(0x0003, FRONT)
    latency = wait_for(lambda: robot.status().fault, 1.0, "the bumper fault")
    status = robot.status()
    assert status.fault == "bumper contact (front)" and status.bumper is True
    # The driver stops the base itself, at once: the next motion frame after the press is a zero, well before
    # the watchdog's next period, and while the runtime keeps commanding forwards.
    keep_sending(robot, 0.5, 0.3)
    first_after = next(cmd for t, cmd in base.motion_commands() if t > pressed_at)
    assert first_after.magnitude == 0
    stop_at = next(t for t, cmd in base.motion_commands() if t > pressed_at and cmd.axis == 0)
    assert stop_at - pressed_at < 0.05 + JITTER_S
    assert moving_commands_after(base, stop_at) == []
    wait_for(lambda: base.velocity() == (0.0, 0.0), 2.0, "the base at rest")
    print(f"\nbumper: fault in status after {latency * 1e3:.0f} ms, stop at the base after "
          f"{(stop_at - pressed_at) * 1e3:.0f} ms")

    # The reset works with the bumper still pressed, so the operator can drive away.
    robot.clear_fault()
    assert robot.status().fault == "" and robot.status().bumper is True
    keep_sending(robot, -0.3, 0.5)
    assert base.velocity()[0] < 0.0 and robot.status().fault == ""

    # A release and a new contact latch again.
    base.set_bumper(0, FRONT)
    wait_for(lambda: robot.status().bumper is False, 1.0, "the release")
    assert robot.status().fault == ""
    base.set_bumper(0x0001, ATRV_MINI.bumper_panels[1][0])
    wait_for(lambda: robot.status().fault, 1.0, "the second fault")
    assert robot.status().fault == "bumper contact (rear)"
    wait_for(lambda: base.velocity() == (0.0, 0.0), 2.0, "the base at rest again")


def test_bits_outside_the_bumper_mask_and_other_addresses_are_not_contacts(make_base, make_robot) -> None:
    base = make_base()
    robot = make_robot(base.path)
    wait_for(lambda: robot.status().bumper is False, 1.0, "the first DIO report")
    base.set_bumper(0x0FF0, FRONT)  # above the panel's corner bits
    time.sleep(0.3)
    assert robot.status().fault == "" and robot.status().bumper is False


def test_a_base_that_starts_pressed_is_held_from_the_first_report(make_base, make_robot) -> None:
    base = make_base()
    base.set_bumper(0x0008, FRONT)
    robot = make_robot(base.path)
    wait_for(lambda: robot.status().fault, 1.0, "the fault")
    assert robot.status().fault == "bumper contact (front)"
    keep_sending(robot, 0.5, 0.3)
    assert base.velocity() == (0.0, 0.0)


def test_dio_reports_are_requested_at_start_up_and_stopped_at_shutdown(make_base) -> None:
    base = make_base()
    robot = RflexRobot(base.path)
    assert robot.wait_link(2.0)
    robot.close()
    wait_for(lambda: len([f for _, f in base.received() if (f.port, f.opcode) == (Port.DIO, DioOp.REPORTS_REQ)]) == 2,
             1.0, "DIO on and off at the base")
    on, off = [f.raw for _, f in base.received() if (f.port, f.opcode) == (Port.DIO, DioOp.REPORTS_REQ)]
    assert (on, off) == (dio(True, ATRV_MINI), dio(False, ATRV_MINI))
    assert on == bytes.fromhex("1B 02 05 00 00 04 00 01 86 A0 26 1B 03")
    assert off == bytes.fromhex("1B 02 05 00 00 04 00 00 00 00 01 1B 03")


def test_the_simulated_base_keeps_a_bounded_frame_log() -> None:
    model = SimRflexModel(ATRV_MINI)
    for k in range(LOG_FRAMES + 100):
        model.receive(Frame(Port.MOT, 10), k * 1e-3)
    assert len(model.log) == LOG_FRAMES
    assert model.log[0][0] == pytest.approx(100e-3)  # the oldest frames went, the newest stayed


def test_set_bumper_refuses_unknown_panels_and_wide_values() -> None:
    model = SimRflexModel(ATRV_MINI)
    with pytest.raises(ValueError, match="DIO address"):
        model.set_bumper(1, 0x31)
    with pytest.raises(ValueError, match="16 bits"):
        model.set_bumper(0x10000)
