"""RflexRobot against a base the test plays byte by byte on a raw pty: malformed, oversized and adversarial reports
must never crash the driver, grow its memory or move the base; known fields of longer reports are still read."""

from __future__ import annotations

import os
import select
import time
import tty
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.messages import Command
from core.rflex_config import ATRV_MINI
from drivers.rflex.driver import RflexRobot
from drivers.rflex.framing import MAX_FRAME_WIRE, START, Frame, FrameDecoder, encode
from drivers.rflex.protocol import AxisVelocity, DioReport, MotionReport, MotOp, Port, SystemStatus
from drivers.robot import command_fault

# End to end on the wall clock: the test plays the base on a raw pty against the driver's reader thread, in real time.
pytestmark = pytest.mark.wallclock

FRONT = ATRV_MINI.bumper_panels[0][0]


class Line:
    """The base's end of a raw pty: write wire bytes to the driver, read back what it sent."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self._decoder = FrameDecoder()
        self.frames: list[Frame] = []

    def send(self, wire: bytes) -> None:
        view = memoryview(wire)
        while view:
            select.select([], [self.master], [], 1.0)
            try:
                view = view[os.write(self.master, view):]
            except BlockingIOError:
                self.drain()  # the driver's frames fill the other direction while we flood this one

    def drain(self) -> list[Frame]:
        """Decode everything the driver has written so far; the new frames."""
        new: list[Frame] = []
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except BlockingIOError:
                break
            new += self._decoder.feed(chunk)
        self.frames += new
        return new

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


@pytest.fixture
def line() -> Iterator[Line]:
    pty_line = Line()
    yield pty_line
    pty_line.close()


@pytest.fixture
def robot(line: Line) -> Iterator[RflexRobot]:
    driver = RflexRobot(line.path, link_timeout_s=30.0, sonar_on=False)
    line.send(SystemStatus(2400, False).encode(1))
    assert driver.wait_link(2.0)
    yield driver
    driver.close()


def wait_for(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def dio_frame(address: int, value: int, extra: bytes = b"") -> bytes:
    report = DioReport(address, value).encode()
    frame = FrameDecoder().feed(report)[0]
    return encode(Port.DIO, 1, frame.data + extra, 3)


def test_malformed_and_foreign_dio_reports_are_not_contacts(line: Line, robot: RflexRobot) -> None:
    bad_before = robot.stats().bad_packets
    line.send(encode(Port.DIO, 1, bytes(6)))  # one byte short of timestamp, address, value
    line.send(dio_frame(0x31, 0xFFFF))  # the B21r's heading-home address: not a bumper here
    line.send(dio_frame(0x99, 0xFFFF))
    assert wait_for(lambda: robot.stats().bad_packets == bad_before + 1)
    time.sleep(0.1)
    status = robot.status()
    assert status.fault == "" and status.bumper is None


def test_a_longer_dio_report_still_latches_the_bumper(line: Line, robot: RflexRobot) -> None:
    line.send(dio_frame(FRONT, 0x0004, extra=b"\x1b" * 40))
    assert wait_for(lambda: robot.status().fault == "bumper contact (front)")
    assert robot.status().bumper is True


@pytest.mark.parametrize("extra", [0, 1, 230])
def test_odometry_reports_of_any_length_from_25_are_read(line: Line, robot: RflexRobot, extra: int) -> None:
    for axis, position in ((0, 1000), (1, 0)):
        data = FrameDecoder().feed(MotionReport(axis, position).encode())[0].data
        line.send(encode(Port.MOT, MotOp.SYSTEM_REPORT, data + bytes(extra), 7))
    assert wait_for(lambda: robot.pose() is not None)


def test_a_flood_of_fillers_from_the_base_costs_nothing_and_the_link_carries_on(line: Line, robot: RflexRobot) -> None:
    flood = START + b"\x1b\x01" * 1_000_000  # 2 MB; 128 KB of this took 35 s before
    started = time.monotonic()
    line.send(flood)
    line.send(SystemStatus(2300, True).encode(2))
    assert wait_for(lambda: robot.status().brake_on is True, timeout_s=20.0)
    elapsed = time.monotonic() - started
    assert robot._decoder.buffered < MAX_FRAME_WIRE
    assert robot.status().fault == "" and robot.status().link_ok
    assert elapsed < 15.0, elapsed
    print(f"\nflood: 2 MB of 1B 01 fillers through the pty and decoded in {elapsed:.2f} s")


def test_no_command_sequence_puts_a_velocity_beyond_the_limits_on_the_wire(line: Line, robot: RflexRobot) -> None:
    """Any floats into send(): the driver keeps running, latches exactly when a command is refused, and every
    velocity frame it writes stays within the configured limits."""
    any_float = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1.3, -1.5, 1.3000001, 1e-300])

    @settings(max_examples=25, deadline=None)
    @given(commands=st.lists(st.tuples(any_float, any_float), min_size=1, max_size=3))
    def run(commands: list[tuple[float, float]]) -> None:
        robot.clear_fault()
        for v, w in commands:
            robot.send(Command(v, w, time.monotonic()))
            time.sleep(0.045)  # past the driver's send pacing, so each command is on the wire before the next
        refused = any(command_fault(Command(v, w, 0.0), ATRV_MINI.max_v_mps, ATRV_MINI.max_omega_rps)
                      for v, w in commands)
        assert bool(robot.status().fault) == refused
        line.drain()  # keep the pty's buffer from filling up and blocking the driver's writes

    run()
    line.drain()
    assert robot.status().link_ok and robot.stats().link_losses == 0
    motion = [AxisVelocity.decode(f) for f in line.frames if (f.port, f.opcode) == (Port.MOT, MotOp.AXIS_SET_DIR)]
    assert any(cmd.magnitude > 0 for cmd in motion), "some commands must have driven"
    limits = (round(ATRV_MINI.max_v_mps * ATRV_MINI.ticks_per_m),
              round(ATRV_MINI.max_omega_rps * ATRV_MINI.ticks_per_rad) + 256)  # + the 0x1B nudge (§2.4.2)
    assert all(cmd.magnitude <= limits[cmd.axis] for cmd in motion)
    assert robot._watchdog.is_alive() and robot._reader.is_alive()


def test_implausible_battery_readings_are_refused_whole_and_the_last_good_one_kept(line: Line,
                                                                                 robot: RflexRobot) -> None:
    assert wait_for(lambda: robot.status().battery_v is not None)
    assert robot.status().battery_v == pytest.approx(25.2)  # the fixture's raw 2400 + 1.2 V offset
    # Negative (signed raw), huge, and 0 ("no reading", R/V): none becomes a reading; the bad ones are counted and
    # their brake byte is not believed either.
    for raw in (-2400, 2**31 - 1, 20_000):
        line.send(SystemStatus(raw, True).encode(4))
    assert wait_for(lambda: robot.stats().battery_rejected == 3)
    assert robot.status().battery_v == pytest.approx(25.2) and robot.status().brake_on is False
    line.send(SystemStatus(0, True).encode(5))
    assert wait_for(lambda: robot.status().brake_on is True)
    assert robot.status().battery_v == pytest.approx(25.2)
    line.send(SystemStatus(2210, False).encode(6))
    assert wait_for(lambda: robot.status().battery_v == pytest.approx(23.3))
    assert robot.status().brake_on is False and robot.stats().battery_rejected == 3


def test_a_status_reply_taken_before_write_returns_times_its_own_request(monkeypatch: pytest.MonkeyPatch,
                                                                          line: Line) -> None:
    """The base may answer, and the reader take the reply, before the driver's ``write()`` has returned.

    The port below replays that race every time: its ``write`` of a status request answers at once and returns
    only after the reader has had 50 ms to take the reply. A request stamped after its write would then keep the
    reply's round trip for the previous request and stay "unanswered" until the next poll, so the link's round
    trip would read at least the time since (RED after a second) while the base answers in microseconds.
    """
    import serial

    import drivers.rflex.driver as driver_module

    requests: list[float] = []

    class AnsweringPort(serial.Serial):
        def write(self, data: bytes) -> int | None:  # type: ignore[override]
            written = super().write(data)
            if bytes(data) == driver_module._STATUS_REQUEST:
                line.send(SystemStatus(2400, False).encode(1))
                time.sleep(0.05)
                requests.append(time.monotonic())
            return written

    monkeypatch.setattr(driver_module.serial, "Serial", AnsweringPort)
    period_s = 0.5
    driver = RflexRobot(line.path, link_timeout_s=30.0, sonar_on=False, status_period_s=period_s)
    try:
        assert driver.wait_link(2.0)
        assert wait_for(lambda: len(requests) >= 2, timeout_s=4 * period_s + 2.0)
        # Most of a poll period after the last request, well before the next one.
        time.sleep(max(0.0, requests[-1] + 0.7 * period_s - time.monotonic()))
        latency = driver.status().latency_s
        assert latency is not None and latency < 0.2, latency
    finally:
        driver.close()
