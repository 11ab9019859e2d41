"""``RflexRobot``: the :class:`drivers.robot.Robot` protocol over an rFLEX serial link (pyserial).

Two threads: a reader that owns the port's life cycle (open, parse, detect LINK LOST, reconnect with exponential
back-off) and a watchdog that re-sends the current velocity at a steady rate, sends zero once the runtime's last
command is older than ``command_timeout_s`` (U's host watchdog, §4.8) and sends nothing while the link is down, so
the base's own failsafe stops it. Stops nobody ramped (that stale zero, an exact zero command such as E-STOP's)
go out at the configured stop accelerations, so the base is at rest sooner than at its driving acceleration. Pose
comes from host-side integration of the cumulative counters (§4.4).

Faults. A command :func:`drivers.robot.command_fault` refuses (NaN, inf, beyond the configured limits) and a bumper
contact (the edge of a bumper bit in the digital-IO report, §4.7) latch a fault: the base is sent a stop at once
(the reader thread writes it on the contact itself, without waiting for the watchdog or the pipeline) and is
kept stopped until :meth:`RflexRobot.clear_fault`. One robot, one port: the port is locked for the driver's
lifetime (:mod:`drivers.rflex.portlock`), so a second driver or process is refused.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import serial

from core.errors import LinkError
from core.messages import Command, Pose2D
from core.rflex_config import ATRV_MINI, RflexConfig
from drivers.rflex.framing import Family, Frame, FrameDecoder
from drivers.rflex.odometry import OdometryIntegrator
from drivers.rflex.portlock import PortLock
from drivers.rflex.protocol import (
    DioReport,
    MotionReport,
    PacketError,
    SonarReport,
    SystemStatus,
    brake,
    decode_report,
    shutdown_sequence,
    startup_sequence,
    status_request,
    stop_commands,
    velocity_commands,
)
from drivers.robot import RobotStatus, command_fault

BAUD = 115200  # §1
_BYTE_S = 10.0 / BAUD  # 8N1: start + 8 data + stop bits per byte
_READ_TIMEOUT_S = 0.02
_STATUS_REQUEST = status_request()  # the request whose reply times the link (§4.6)


@dataclass(frozen=True, slots=True)
class RflexStats:
    """Link and parser counters since construction."""

    frames: int  # valid frames decoded
    rejected_candidates: int  # 1B 02 starts that failed framing or checksum
    discarded_bytes: int  # bytes not part of any valid frame
    bad_packets: int  # valid frames with a known opcode but the wrong length
    odometry_rejected: int  # implausible counter steps dropped (§6.4)
    link_losses: int
    reconnects: int
    battery_rejected: int = 0  # status replies whose voltage was not a plausible reading (dropped whole)


class RflexRobot:
    """An rFLEX base (ATRV-Mini by default) on serial port ``port``, as a :class:`drivers.robot.Robot`.

    Opening fails with :class:`LinkError` if the port cannot be opened or another driver (here or in another
    process) holds it; later losses are reported through ``status()`` ("LINK LOST ...") and repaired by
    reconnecting, and faults (a refused command, a bumper contact) through ``status().fault`` until
    :meth:`clear_fault`. ``pose()`` is in the odometry frame, which starts at ``initial_pose`` (world frame, m/rad)
    when both counters have reported. Call :meth:`close` (or use ``with``) to stop the base, set the brake and shut
    the streams down.
    """

    def __init__(self, port: str, config: RflexConfig = ATRV_MINI, *, initial_pose: Pose2D = Pose2D(0.0, 0.0, 0.0),
                 sonar_on: bool = True, release_brake: bool = True, brake_on_close: bool = True,
                 watchdog_hz: float = 10.0, command_timeout_s: float = 0.5, link_timeout_s: float = 0.5,
                 status_period_s: float = 1.0, max_command_hz: float = 25.0, backoff_initial_s: float = 0.1,
                 backoff_max_s: float = 2.0, family: Family = Family.AUTO) -> None:
        self.port = port
        self.config = config
        self._sonar_on = sonar_on
        self._release_brake = release_brake
        self._brake_on_close = brake_on_close
        self._period_s = 1.0 / watchdog_hz
        self._min_gap_s = 1.0 / max_command_hz  # send() wakes the watchdog, but never floods the link (§6.7)
        self._command_timeout_s = command_timeout_s
        self._link_timeout_s = link_timeout_s
        self._status_period_s = status_period_s
        self._backoff_initial_s = backoff_initial_s
        self._backoff_max_s = backoff_max_s
        self._clock = time.monotonic

        self._lock = threading.Lock()  # state below
        self._command: Command | None = None
        self._command_time = -math.inf
        self._link_ok = False
        self._message = f"connecting to {port}"
        self._battery_v: float | None = None
        self._battery_rejected = 0
        self._odometry_at = self._clock()  # the newest odometry report (driver start until the first)
        self._status_sent_at: float | None = None  # the newest status request written
        self._status_waiting_since: float | None = None  # the oldest status request still unanswered
        self._latency_s: float | None = None  # the last measured status round trip
        self._brake_on: bool | None = None
        self._fault = ""  # the latched fault's reason; empty when none holds
        self._bumpers: dict[int, bool] = {}  # DIO address -> pressed, for the panels that have reported
        self._sonar: dict[int, float] = {}
        self._odometry = OdometryIntegrator(config, initial_pose)
        self._bad_packets = 0
        self._link_losses = 0
        self._reconnects = 0
        self._write_error: str | None = None
        self._last_rx = -math.inf
        self._opened_at = -math.inf
        self._link_up = threading.Event()

        self._io_lock = threading.Lock()  # the port and write pacing
        self._serial: serial.Serial | None = None
        self._next_write_at = 0.0
        self._decoder = FrameDecoder(family)  # reader thread only
        self._backoff_s = backoff_initial_s
        self._retry_at = 0.0

        self._stop = threading.Event()
        self._wake = threading.Event()
        self._closed = False
        self._port_lock = PortLock(port)
        try:
            self._install(self._open())
        except BaseException:
            self._port_lock.release()
            raise
        self._reader = threading.Thread(target=self._reader_loop, name=f"rflex-reader {port}", daemon=True)
        self._watchdog = threading.Thread(target=self._watchdog_loop, name=f"rflex-watchdog {port}", daemon=True)
        self._reader.start()
        self._watchdog.start()

    # --- Robot protocol ---

    def send(self, command: Command) -> None:
        """Make ``command`` (m/s, rad/s) current; never blocks. Freshness is judged by the time of this call.

        A command outside the configured limits or not finite is refused: the base is stopped and the fault
        latched. While a fault holds, commands are ignored.
        """
        refused = command_fault(command, self.config.max_v_mps, self.config.max_omega_rps)
        with self._lock:
            if refused is not None:
                self._latch(refused)
            elif not self._fault:
                self._command = command
                self._command_time = self._clock()
        self._wake.set()

    def clear_fault(self) -> None:
        """Forget the latched fault (even with a bumper still pressed); only commands sent after this move the base."""
        with self._lock:
            self._fault = ""
            self._command = None

    def pose(self) -> Pose2D | None:
        """Odometry pose (m, rad), or None until both axes have reported."""
        with self._lock:
            return self._odometry.pose()

    def status(self) -> RobotStatus:
        """Link, battery, brake, fault and bumper; the odometry age and the link's round trip as of this call."""
        with self._lock:
            now = self._clock()
            bumper = any(self._bumpers.values()) if self._bumpers else None
            latency = self._latency_s
            if self._status_waiting_since is not None:
                # A reply overdue longer than the last round trip: the round trip is at least this long.
                latency = max(latency or 0.0, now - self._status_waiting_since)
            return RobotStatus(self._link_ok, self._message, self._battery_v, self._brake_on, self._fault, bumper,
                               odometry_age_s=now - self._odometry_at, latency_s=latency)

    def close(self) -> None:
        """Stop the threads, send the shutdown sequence (zero velocity, brake, streams off) and close the port."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        self._watchdog.join()
        self._reader.join()
        self._write(shutdown_sequence(self.config, set_brake=self._brake_on_close))
        with self._io_lock:
            if self._serial is not None:
                self._serial.close()
                self._serial = None
        self._port_lock.release()
        with self._lock:
            self._link_ok = False
            self._message = f"closed {self.port}"
        self._link_up.clear()

    def __enter__(self) -> RflexRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- extras ---

    def wait_link(self, timeout_s: float) -> bool:
        """Block until the link is up (a valid frame has arrived) or ``timeout_s`` passes; True if up."""
        return self._link_up.wait(timeout_s)

    def set_brake(self, on: bool) -> None:
        """Set (True) or release the brake, then ask for a status report so ``status().brake_on`` follows."""
        self._write([brake(on), status_request()])

    def sonar(self) -> dict[int, float]:
        """Latest range (m) per sonar id (16 x bank + transducer); ``math.inf`` where there was no echo."""
        with self._lock:
            return dict(self._sonar)

    def stats(self) -> RflexStats:
        with self._lock:
            odometry = self._odometry.stats()
            d = self._decoder.stats
            return RflexStats(d.frames, d.rejected, d.discarded_bytes, self._bad_packets, odometry.rejected,
                              self._link_losses, self._reconnects, self._battery_rejected)

    # --- the port ---

    def _open(self) -> serial.Serial:
        try:
            # §1: 115200 8N1, raw, no flow control of either kind.
            # exclusive: flock on the device itself, for a second path to it and for other programs (portlock).
            port = serial.Serial(self.port, baudrate=BAUD, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                                 stopbits=serial.STOPBITS_ONE, timeout=_READ_TIMEOUT_S, write_timeout=0.5,
                                 xonxoff=False, rtscts=False, dsrdtr=False, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            cause = exc.__context__ if isinstance(exc.__context__, OSError) else exc
            if not isinstance(cause, BlockingIOError):
                reason = getattr(cause, "strerror", None) or str(cause)
                raise LinkError(f"cannot open rFLEX port {self.port}: {reason}") from exc
            port = None  # exclusive=True found the device flocked
        if port is None:
            # Raised outside the handler, with no OS error behind it: check-rig reports the OS error behind a
            # LinkError, and EAGAIN would hide who has the port.
            raise LinkError(f"rFLEX port {self.port} is in use by another program (the device is locked)")
        port.reset_input_buffer()  # §1: the input buffer is flushed on open
        return port

    def _install(self, port: serial.Serial) -> None:
        """Adopt a freshly opened port and send the start-up sequence (§4.1)."""
        self._decoder.reset()
        with self._io_lock:
            self._serial = port
        with self._lock:
            self._opened_at = self._clock()
            self._write_error = None
        self._write(startup_sequence(self.config, release_brake=self._release_brake, sonar_on=self._sonar_on))

    def _write(self, frames: list[bytes]) -> bool:
        """Write frames paced (§4.8: a frame's wire time plus 1 ms between writes); False if the port is gone."""
        with self._io_lock:
            return self._write_locked(frames)

    def _write_locked(self, frames: list[bytes]) -> bool:
        """:meth:`_write` for a caller that holds ``_io_lock``."""
        port = self._serial
        if port is None:
            return False
        try:
            for frame in frames:
                delay = self._next_write_at - self._clock()
                if delay > 0:
                    time.sleep(delay)
                if frame == _STATUS_REQUEST:
                    # Stamped before the write: the base may answer, and the reader take the reply, before write()
                    # returns; a reply taken before its request's stamp timed the previous request (~1 s, RED) and
                    # left this one waiting a whole poll period.
                    self._status_written(self._clock())
                port.write(frame)
                written = self._clock()
                self._next_write_at = written + len(frame) * _BYTE_S + 0.001
        except (serial.SerialException, OSError) as exc:
            with self._lock:
                self._write_error = f"write failed: {exc}"
            return False
        return True

    def _status_written(self, now: float) -> None:
        """A status request went out at ``now``: the round trip runs from it (and from the oldest unanswered one)."""
        with self._lock:
            self._status_sent_at = now
            if self._status_waiting_since is None:
                self._status_waiting_since = now

    def _send_motion(self, command: Command | None, extra: list[bytes]) -> None:
        """Send ``command``'s velocities, or the stop for None, an exact zero or a latched fault; then ``extra``.

        The fault is read under the port lock, so a fault the reader latched (and stopped on) while this command
        was chosen can never be overtaken by it on the wire.
        """
        with self._io_lock:
            with self._lock:
                if self._fault:
                    command = None
            if command is None or (command.v, command.omega) == (0.0, 0.0):
                frames = list(stop_commands(self.config))
            else:
                frames = list(velocity_commands(command.v, command.omega, self.config))
            self._write_locked(frames + extra)

    def _latch(self, reason: str) -> None:
        """Latch a fault (caller holds ``_lock``): drop the current command; the first reason is kept until cleared."""
        self._command = None
        if not self._fault:
            self._fault = reason

    def _drop(self, reason: str) -> None:
        """Declare LINK LOST, close the port and schedule a reconnect after the current back-off."""
        with self._io_lock:
            if self._serial is not None:
                try:
                    self._serial.close()
                except (serial.SerialException, OSError):
                    pass  # the device is already gone; closing is best effort
                self._serial = None
        delay = self._backoff_s
        self._retry_at = self._clock() + delay
        self._backoff_s = min(2.0 * self._backoff_s, self._backoff_max_s)
        with self._lock:
            if self._link_ok:
                self._link_losses += 1
            self._link_ok = False
            self._message = f"LINK LOST on {self.port}: {reason}; reconnecting in {delay:.1f} s"
        self._link_up.clear()

    # --- threads ---

    def _reader_loop(self) -> None:
        while not self._stop.is_set():
            if self._serial is None:
                if self._stop.wait(max(0.0, self._retry_at - self._clock())):
                    return
                try:
                    port = self._open()
                except LinkError as exc:
                    self._drop(str(exc))
                    continue
                self._install(port)
                with self._lock:
                    self._reconnects += 1
                continue
            try:
                chunk = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                self._drop(f"read failed ({exc})")
                continue
            now = self._clock()
            for frame in self._decoder.feed(chunk):
                self._handle(frame, now)
            with self._lock:
                write_error = self._write_error
                quiet_s = now - max(self._last_rx, self._opened_at)
            if write_error is not None:
                self._drop(write_error)
            elif quiet_s > self._link_timeout_s:
                self._drop(f"no data for {quiet_s:.2f} s")

    def _handle(self, frame: Frame, now: float) -> None:
        try:
            report = decode_report(frame)
        except PacketError:
            with self._lock:
                self._bad_packets += 1
            return
        contact = False
        with self._lock:
            self._last_rx = now
            if not self._link_ok:
                self._link_ok = True
                self._message = f"ok on {self.port}"
                self._backoff_s = self._backoff_initial_s
                self._link_up.set()
            if isinstance(report, MotionReport):
                self._odometry.update(report.axis, report.position, now)
                self._odometry_at = now
            elif isinstance(report, SystemStatus):
                self._status_reply(report, now)
            elif isinstance(report, SonarReport):
                for sonar_id, raw in report.readings:
                    self._sonar[sonar_id] = self._sonar_range(raw)
            elif isinstance(report, DioReport):
                contact = self._bumper_report(report)
        if contact:
            self._write(list(stop_commands(self.config)))  # at once, from this thread: no wait for the watchdog

    def _status_reply(self, report: SystemStatus, now: float) -> None:
        """Take a status reply received at ``now`` (caller holds ``_lock``): the round trip, battery and brake.

        A voltage that is no plausible reading (:meth:`SystemStatus.volts`) drops the whole reply: the frame passed
        the XOR, so its brake byte is no more trustworthy than its voltage. Raw 0 is "no reading" and keeps the
        last voltage. The reply answers the newest request (replies carry no request id, §4.1).
        """
        if self._status_sent_at is not None:
            self._latency_s = now - self._status_sent_at
        self._status_waiting_since = None
        volts = report.volts(self.config)
        if volts is None and report.voltage_raw != 0:
            self._battery_rejected += 1
            return
        if volts is not None:
            self._battery_v = volts
        self._brake_on = report.brake_on

    def _bumper_report(self, report: DioReport) -> bool:
        """Track a bumper panel's state (caller holds ``_lock``); True on a contact edge, which latches a fault.

        A panel's first report counts as an edge when pressed: a base that starts against a wall is stopped too.
        """
        panel = self.config.bumper_panel(report.address)
        if panel is None:
            return False
        pressed = bool(report.value & self.config.bumper_mask)
        edge = pressed and not self._bumpers.get(report.address, False)
        self._bumpers[report.address] = pressed
        if edge:
            self._latch(f"bumper contact ({panel})")
        return edge

    def _sonar_range(self, raw: int) -> float:
        """Metres from a raw sonar range: no echo -> inf, clamped at the configured maximum (§4.5)."""
        if raw >= self.config.sonar_no_echo_raw:
            return math.inf
        return min(raw, self.config.sonar_max_raw) / self.config.sonar_raw_per_m

    def _watchdog_loop(self) -> None:
        now = self._clock()
        next_send = now
        next_status = now + self._status_period_s
        last_sent = -math.inf
        while not self._stop.is_set():
            now = self._clock()
            with self._lock:
                stale_at = self._command_time + self._command_timeout_s
            # Wake for the periodic re-send, for a new command, and exactly when the current one goes stale.
            wake_at = min(next_send, stale_at) if now < stale_at else next_send
            if self._wake.wait(max(0.0, wake_at - now)):
                self._wake.clear()
                gap = last_sent + self._min_gap_s - self._clock()
                if gap > 0 and self._stop.wait(gap):
                    return
            if self._stop.is_set():
                return
            now = self._clock()
            with self._lock:
                link_ok = self._link_ok
                command = self._command
                fresh = command is not None and now - self._command_time < self._command_timeout_s
            next_send = now + self._period_s
            if not link_ok:
                continue  # stop commanding: the base's failsafe (§4.8) stops it if the link is really gone
            # A stale command (the runtime froze), an exact zero (E-STOP; the controller's own stops ramp down to
            # it, so only unramped stops arrive as a jump to zero) and a latched fault stop at the stop
            # accelerations.
            extra: list[bytes] = []
            if now >= next_status:
                extra.append(status_request())  # §4.6: not too often, it "overwhelms" the base
                next_status = now + self._status_period_s
            self._send_motion(command if fresh else None, extra)
            last_sent = now
