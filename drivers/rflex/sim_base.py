"""A simulated rFLEX base that speaks the real protocol, over a pseudo-terminal.

:class:`SimRflexModel` is the base itself with no thread and no clock: it takes decoded host frames and the time,
integrates skid-steer (unicycle) kinematics under acceleration limits into the two cumulative counters, and
produces the byte strings the base would send (odometry, sonar, status, digital IO with the bumper bits).
:class:`SimRflexBase` runs it on a thread behind ``os.openpty()``: a driver opens :attr:`SimRflexBase.path` (a
symlink the base owns, so the path survives an unplug/replug) with pyserial exactly as it would open
``/dev/ttyS1``. Faults (corrupt bytes, dropped frames, silence, port gone, a bumper contact) are injected on the
base -> host direction and are deterministic for a seed.
"""

from __future__ import annotations

import math
import os
import random
import select
import shutil
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from core.angles import wrap_angle
from core.errors import LinkError
from core.messages import Pose2D
from core.rflex_config import ATRV_MINI, RflexConfig
from drivers.rflex.framing import Frame, FrameDecoder
from drivers.rflex.protocol import (
    SONAR_ON,
    AxisVelocity,
    DioOp,
    DioReport,
    DioRequest,
    MotionReport,
    MotOp,
    OdometryRequest,
    PacketError,
    Port,
    SonarOp,
    SonarReport,
    SonarRun,
    SysOp,
    SystemStatus,
    to_int32,
)
from drivers.sim.battery import SimBattery

SonarSource = Callable[[int, Pose2D], float]
"""Range (m) seen by sonar ``id`` from the base's true pose; ``math.inf`` means no echo."""

ContactCheck = Callable[[Pose2D, Pose2D], bool]
"""True when the move from the first true pose to the second is blocked (the bumper is hit): the base halts."""

_SUBSTEP_S = 0.005  # kinematics step; well below the 0.1 s report period
#: Host frames the model keeps (:attr:`SimRflexModel.log`): minutes of a driver's traffic (start-up, two velocity
#: frames at 10-25 Hz, status), far more than any test looks back, and bounded for long runs.
LOG_FRAMES = 8192


def fixed_range(range_m: float = 1.5) -> SonarSource:
    """A sonar source that reports the same range (m) on every transducer."""
    return lambda _sonar_id, _pose: range_m


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Faults on the base -> host stream: per-byte probability of one flipped bit, per-frame drop probability, and
    ``delay_s``, how long (s) every frame is held back before it goes on the wire (a slow link: replies, and so the
    driver's round trip, are that much later; frames keep their order)."""

    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    delay_s: float = 0.0


class FaultInjector:
    """Applies a :class:`FaultConfig` to outgoing frames; the same seed and frame sequence give the same faults."""

    def __init__(self, seed: int) -> None:
        self._rng = random.Random(seed)
        self.frames = 0
        self.dropped = 0
        self.corrupted = 0

    def apply(self, frame: bytes, faults: FaultConfig) -> bytes:
        """The bytes actually put on the wire for ``frame``: empty if dropped, bit-flipped if corrupted."""
        self.frames += 1
        if faults.drop_rate and self._rng.random() < faults.drop_rate:
            self.dropped += 1
            return b""
        if not faults.corrupt_rate:
            return frame
        out = bytearray(frame)
        # Geometric gaps between corrupted bytes: one RNG draw per fault rather than per byte.
        i = self._next_gap(faults.corrupt_rate)
        hit = False
        while i < len(out):
            out[i] ^= 1 << self._rng.randrange(8)
            hit = True
            i += 1 + self._next_gap(faults.corrupt_rate)
        self.corrupted += hit
        return bytes(out)

    def _next_gap(self, rate: float) -> int:
        if rate >= 1.0:
            return 0
        return int(math.log(1.0 - self._rng.random()) / math.log(1.0 - rate))


class SimRflexModel:
    """The simulated base: protocol state machine plus kinematics, driven by explicit times (s).

    Ground truth is a world-frame pose integrated from the actual velocities, which follow the commanded ones under
    the commanded accelerations. The counters advance by the same motion (ticks = m x ticks_per_m, rad x
    ticks_per_rad) and are reported as wrapped int32. The rFLEX failsafe (§4.8) zeroes the targets when no
    AXIS_SET_DIR has arrived for ``failsafe_timeout_s``; the brake (§4.2) holds the base still. ``contact``, when
    given, puts the base in a world: a blocked step halts it where it is (both velocities zero, the counters do not
    advance, as with stalled wheels) and counts in :attr:`bumps`. :attr:`battery` (a
    :class:`drivers.sim.battery.SimBattery`, starting at ``battery_v``) drains with the actual velocities and is
    reported in every SYS_STATUS reply; setting :attr:`battery_v` makes it low at once (fault injection). The bumper
    bits are set by :meth:`set_bumper` only (fault injection; ``contact`` does not press them) and reported on DIO
    once the host asks (§4.7): every DIO period, and at once when they change.
    """

    def __init__(self, config: RflexConfig = ATRV_MINI, *, initial_pose: Pose2D = Pose2D(0.0, 0.0, 0.0),
                 initial_counters: tuple[int, int] = (0, 0), battery_v: float = 25.2, brake_on: bool = True,
                 failsafe_timeout_s: float = 0.5, sonar_source: SonarSource | None = None,
                 escape_output: bool = True, start_time: float = 0.0, contact: ContactCheck | None = None) -> None:
        self.config = config
        self.contact = contact
        self.bumps = 0  # steps refused by ``contact``
        self.battery = SimBattery(volts=battery_v)  # drains with the motion below; reported on SYS_STATUS
        self.brake_on = brake_on
        self.failsafe_timeout_s = failsafe_timeout_s
        self.sonar_source = sonar_source or fixed_range()
        self.escape_output = escape_output  # §2.4.4: the base is believed to send 1B as 1B 00
        # The latest LOG_FRAMES host frames received, with their times.
        self.log: deque[tuple[float, Frame]] = deque(maxlen=LOG_FRAMES)
        self._x, self._y, self._yaw = initial_pose.x, initial_pose.y, initial_pose.yaw
        self._counters = [float(initial_counters[0]), float(initial_counters[1])]
        self._velocity = [0.0, 0.0]  # actual m/s, rad/s
        self._target = [0.0, 0.0]
        self._acc = [config.trans_acc_mps2, config.rot_acc_rps2]
        self._time = start_time
        self._start = start_time
        self._last_motion = -math.inf
        self._odom_period = 0.0
        self._odom_mask = 0
        self._next_odom = math.inf
        self._sonar_period = 0.0
        self._next_sonar = math.inf
        self._sonar_bank = 0
        self._dio_period = 0.0
        self._next_dio = math.inf
        self._bumpers = {address: 0 for address, _ in config.bumper_panels}  # DIO address -> 16-bit value
        self._bumpers_changed: set[int] = set()
        self._ident = 0

    # --- observation (ground truth) ---

    def true_pose(self) -> Pose2D:
        """World-frame pose (m, rad wrapped to (-pi, pi])."""
        return Pose2D(self._x, self._y, wrap_angle(self._yaw))

    def velocity(self) -> tuple[float, float]:
        """Actual (v m/s, omega rad/s)."""
        return self._velocity[0], self._velocity[1]

    def counters(self) -> tuple[int, int]:
        """The (distance, bearing) counters as the base would report them (int32 ticks)."""
        return to_int32(round(self._counters[0])), to_int32(round(self._counters[1]))

    @property
    def battery_v(self) -> float:
        """The battery's present voltage (V), as the next status reply reports it."""
        return self.battery.volts

    @battery_v.setter
    def battery_v(self, volts: float) -> None:
        self.battery.set_volts(volts)  # fault injection: a low battery at once

    def set_bumper(self, value: int, address: int | None = None) -> None:
        """Set the bumper bits of the panel at DIO ``address`` (default: the first configured panel); 0 releases."""
        address = self.config.bumper_panels[0][0] if address is None else address
        valid = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 0xFFFF
        if address not in self._bumpers or not valid:
            raise ValueError(f"no bumper panel at DIO address {address!r}, or value {value!r} is not 16 bits")
        if self._bumpers[address] != value:
            self._bumpers[address] = value
            self._bumpers_changed.add(address)

    def motion_commands(self) -> list[tuple[float, AxisVelocity]]:
        """The AXIS_SET_DIR frames in :attr:`log`, with their times."""
        return [(t, AxisVelocity.decode(f)) for t, f in self.log
                if (f.port, f.opcode) == (Port.MOT, MotOp.AXIS_SET_DIR) and len(f.data) == 14]

    # --- protocol ---

    def receive(self, frame: Frame, now: float) -> list[bytes]:
        """Act on one host frame at time ``now``; returns any immediate replies (wire bytes)."""
        self.advance_physics(now)
        self.log.append((now, frame))
        key = (frame.port, frame.opcode)
        try:
            if key == (Port.MOT, MotOp.AXIS_SET_DIR):
                cmd = AxisVelocity.decode(frame)
                if cmd.axis in (0, 1):
                    scale = self.config.ticks_per_m if cmd.axis == 0 else self.config.ticks_per_rad
                    self._target[cmd.axis] = cmd.signed_velocity / scale
                    if cmd.acceleration > 0:
                        self._acc[cmd.axis] = cmd.acceleration / scale
                    self._last_motion = now
            elif key == (Port.MOT, MotOp.SYSTEM_REPORT_REQ):
                req = OdometryRequest.decode(frame)
                on = req.period > 0 and req.mask != 0
                self._odom_period = req.period * 1e-6 if on else 0.0  # §4.4: believed µs
                self._odom_mask = req.mask if on else 0
                self._next_odom = now + self._odom_period if on else math.inf
            elif key == (Port.DIO, DioOp.REPORTS_REQ):
                period = DioRequest.decode(frame).period
                self._dio_period = period * 1e-6  # believed µs, like odometry's
                self._next_dio = now + self._dio_period if period else math.inf
                # Our choice (no source says): the state goes out at once, so a base already pressed is known
                # before the first period.
                self._bumpers_changed = set(self._bumpers) if period else set()
            elif key == (Port.MOT, MotOp.BRAKE_SET):
                self.brake_on = True
            elif key == (Port.MOT, MotOp.BRAKE_RELEASE):
                self.brake_on = False
            elif key == (Port.SYS, SysOp.STATUS) and not frame.data:
                return [self._emit(SystemStatus(self._voltage_raw(), self.brake_on, self._stamp(now)))]
            elif key == (Port.SONAR, SonarOp.RUN):
                run = SonarRun.decode(frame)
                # Transducers fire one after another; a bank report every echo delay x bank size.
                echo_s = (run.echo_delay or self.config.sonar_echo_delay_us) * 1e-6
                self._sonar_period = echo_s * max(self.config.sonar_banks) if run.mode == SONAR_ON else 0.0
                self._next_sonar = now + self._sonar_period if run.mode == SONAR_ON else math.inf
        except PacketError:
            pass  # a real base ignores what it cannot parse; the log keeps the frame for tests
        return []

    def advance(self, now: float) -> list[bytes]:
        """Integrate up to ``now`` and return the reports that fall due (wire bytes)."""
        self.advance_physics(now)
        out: list[bytes] = []
        if now >= self._next_odom:
            for axis in (0, 1):
                if self._odom_mask & (1 << axis):
                    scale = self.config.ticks_per_m if axis == 0 else self.config.ticks_per_rad
                    out.append(self._emit(MotionReport(axis=axis, position=self.counters()[axis],
                                                       velocity=round(self._velocity[axis] * scale),
                                                       timestamp=self._stamp(now))))
            # Never burst to catch up after a stall: the next report is one period from now at the latest.
            self._next_odom = max(self._next_odom + self._odom_period, now)
        if now >= self._next_sonar:
            out.append(self._emit(self._sonar_report(now)))
            self._next_sonar = max(self._next_sonar + self._sonar_period, now)
        out += self._dio_reports(now)
        return out

    def _dio_reports(self, now: float) -> list[bytes]:
        """The bumper panels' DIO reports due at ``now``: all of them each period, a changed one at once."""
        if self._next_dio == math.inf:
            return []  # the host has not asked (or has stopped them); the state goes out once it asks
        if now >= self._next_dio:
            due = list(self._bumpers)
            self._next_dio = max(self._next_dio + self._dio_period, now)
        else:
            due = sorted(self._bumpers_changed)
        self._bumpers_changed.clear()
        return [self._emit(DioReport(address, self._bumpers[address], self._stamp(now))) for address in due]

    def advance_physics(self, now: float) -> None:
        """Integrate the kinematics from the last time to ``now`` in small steps."""
        while self._time < now:
            dt = min(_SUBSTEP_S, now - self._time)
            self._time += dt
            failsafe = self._time - self._last_motion > self.failsafe_timeout_s
            self.battery.drain(dt, self._velocity[0], self._velocity[1])
            if self.brake_on:
                self._velocity = [0.0, 0.0]
                continue
            avg = [0.0, 0.0]
            for axis in (0, 1):
                target = 0.0 if failsafe else self._target[axis]
                old = self._velocity[axis]
                step = self._acc[axis] * dt
                new = min(target, old + step) if target > old else max(target, old - step)
                self._velocity[axis] = new
                avg[axis] = 0.5 * (old + new)
            distance, turn = avg[0] * dt, avg[1] * dt
            heading = self._yaw + 0.5 * turn
            x, y = self._x + distance * math.cos(heading), self._y + distance * math.sin(heading)
            if self.contact is not None and (distance or turn) and self.contact(
                    Pose2D(self._x, self._y, self._yaw), Pose2D(x, y, self._yaw + turn)):
                self._velocity = [0.0, 0.0]
                self.bumps += 1
                continue
            self._x, self._y = x, y
            self._yaw += turn
            self._counters[0] += distance * self.config.ticks_per_m
            self._counters[1] += turn * self.config.ticks_per_rad

    def _emit(self, packet: MotionReport | SonarReport | SystemStatus | DioReport) -> bytes:
        # §2.1: packets returned from the base carry increasing IDs.
        self._ident = (self._ident + 1) & 0xFF
        return packet.encode(self._ident, escape=self.escape_output)

    def _stamp(self, now: float) -> int:
        return round((now - self._start) * 1000.0) & 0xFFFFFFFF  # ms; the real units are unknown (§4.4)

    def _voltage_raw(self) -> int:
        # §4.6 inverted; at least 1 (raw 0 means "no reading"), at most what the signed field holds.
        return min(max(1, round((self.battery_v - self.config.power_offset_v) * 100.0)), 0x7FFFFFFF)

    def _sonar_report(self, now: float) -> SonarReport:
        bank = self._sonar_bank
        self._sonar_bank = (bank + 1) % len(self.config.sonar_banks)
        pose = self.true_pose()
        readings = []
        for transducer in range(self.config.sonar_banks[bank]):
            sonar_id = 16 * bank + transducer
            range_m = self.sonar_source(sonar_id, pose)
            if math.isfinite(range_m) and range_m >= 0.0:
                raw = min(round(range_m * self.config.sonar_raw_per_m), self.config.sonar_no_echo_raw - 1)
            else:
                raw = self.config.sonar_no_echo_raw
            readings.append((sonar_id, raw))
        return SonarReport(readings=tuple(readings), timestamp=self._stamp(now))


class SimRflexBase:
    """:class:`SimRflexModel` on a thread behind a pseudo-terminal, with fault injection.

    ``path`` is a symlink to the current pty slave; ``unplug`` removes it and closes the pty, and the replug makes a
    new pty and points the same symlink at it, as udev would for a USB adapter. Without ``link_path`` the symlink
    lives in a temporary directory the base removes on :meth:`stop`. ``model_options`` go to
    :class:`SimRflexModel` (initial_pose, initial_counters, battery_v, brake_on, failsafe_timeout_s, sonar_source,
    escape_output, contact; ``contact`` and ``sonar_source`` are called on the base's thread). Use as a context
    manager, or call :meth:`start` and :meth:`stop`.
    """

    def __init__(self, config: RflexConfig = ATRV_MINI, *, link_path: str | os.PathLike[str] | None = None,
                 seed: int = 0, faults: FaultConfig = FaultConfig(), **model_options: Any) -> None:
        if link_path is None:
            self._owned_dir: str | None = tempfile.mkdtemp(prefix="sim-rflex-")
            self.path = os.path.join(self._owned_dir, "ttyRFLEX")
        else:
            self._owned_dir = None
            self.path = str(link_path)
        self._clock = time.monotonic
        self.model = SimRflexModel(config, start_time=self._clock(), **model_options)
        self.injector = FaultInjector(seed)
        self._faults = faults
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._decoder = FrameDecoder()
        self._master: int | None = None
        self._slave: int | None = None
        self._silent_until = -math.inf
        self._replug_at = math.inf
        self._unplug_request: tuple[float, threading.Event] | None = None
        self._outbox: deque[tuple[float, bytes]] = deque()  # (due time, wire bytes), held back by delay_s

    # --- lifecycle ---

    def start(self) -> SimRflexBase:
        """Create the pty and the symlink, and start the base thread."""
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name="sim-rflex-base", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, close the pty and remove the symlink (and the temp dir it owns)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
        if self._owned_dir is not None:
            shutil.rmtree(self._owned_dir, ignore_errors=True)

    def __enter__(self) -> SimRflexBase:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- ground truth and control of the simulation ---

    def true_pose(self) -> Pose2D:
        with self._lock:
            return self.model.true_pose()

    def velocity(self) -> tuple[float, float]:
        with self._lock:
            return self.model.velocity()

    def motion_commands(self) -> list[tuple[float, AxisVelocity]]:
        """The AXIS_SET_DIR frames among :meth:`received` (monotonic time, packet)."""
        with self._lock:
            return self.model.motion_commands()

    def received(self) -> list[tuple[float, Frame]]:
        """The latest host frames received (monotonic time, frame), at most ``LOG_FRAMES``."""
        with self._lock:
            return list(self.model.log)

    def brake_on(self) -> bool:
        with self._lock:
            return self.model.brake_on

    def bumps(self) -> int:
        """Steps the model's ``contact`` check refused so far."""
        with self._lock:
            return self.model.bumps

    def set_battery(self, volts: float) -> None:
        """Make the battery read ``volts`` (V) now (fault injection: a low battery); it drains on from there."""
        with self._lock:
            self.model.battery_v = volts

    def battery_v(self) -> float:
        """The battery's present voltage (V), the ground truth of what the driver should show."""
        with self._lock:
            return self.model.battery_v

    def set_bumper(self, value: int, address: int | None = None) -> None:
        """Press (non-zero bits) or release (0) a bumper panel; see :meth:`SimRflexModel.set_bumper`."""
        with self._lock:
            self.model.set_bumper(value, address)

    def set_faults(self, faults: FaultConfig) -> None:
        with self._lock:
            self._faults = faults

    def silence(self, duration_s: float) -> None:
        """Stop transmitting for ``duration_s`` (the base keeps receiving and moving, like a cut TX line)."""
        with self._lock:
            self._silent_until = self._clock() + duration_s

    def unplug(self, duration_s: float) -> None:
        """Close the pty and remove the symlink now; make a new pty behind the same path after ``duration_s``."""
        done = threading.Event()
        with self._lock:
            # The base thread closes the fds itself: closing them under its select() could let it read a
            # recycled descriptor number.
            self._unplug_request = (duration_s, done)
        done.wait(timeout=1.0)

    # --- internals ---

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        # Raw at once: a cooked slave would echo the base's own output back into the master before a host opens it.
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = f"{self.path}.{os.getpid()}.tmp"
        try:
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.path)  # atomic: a host never sees a missing or half-made link during a replug
        except OSError as exc:
            self._close_pty()
            raise LinkError(f"cannot create simulated rFLEX port {self.path}: {exc.strerror or exc}") from exc
        self._decoder.reset()
        self._replug_at = math.inf

    def _close_pty(self) -> None:
        self._outbox.clear()  # what was on its way is lost with the line
        if os.path.lexists(self.path):
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if self._unplug_request is not None:
                    duration_s, done = self._unplug_request
                    self._unplug_request = None
                    self._close_pty()
                    self._replug_at = self._clock() + duration_s
                    done.set()
                if self._master is None and self._clock() >= self._replug_at:
                    self._open_pty()
                master = self._master
            if master is None:
                with self._lock:
                    self.model.advance_physics(self._clock())
                self._stop.wait(_SUBSTEP_S)
                continue
            data = b""
            try:
                if select.select([master], [], [], _SUBSTEP_S)[0]:
                    data = os.read(master, 4096)
            except OSError:
                data = b""
            with self._lock:
                now = self._clock()
                out: list[bytes] = []
                for frame in self._decoder.feed(data):
                    out += self.model.receive(frame, now)
                out += self.model.advance(now)
                if now < self._silent_until:
                    continue
                due = now + max(0.0, self._faults.delay_s)
                self._outbox.extend((due, self.injector.apply(packet, self._faults)) for packet in out)
                while self._outbox and self._outbox[0][0] <= now:
                    wire = self._outbox.popleft()[1]
                    try:
                        os.write(master, wire)
                    except (BlockingIOError, OSError):
                        pass  # nobody is reading the slave: bytes fall on the floor, as on a real line
