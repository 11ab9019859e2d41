"""rFLEX ports, opcodes, packets and command builders (fact sheet §3-§4).

Packets are frozen dataclasses in controller units (ticks, raw counts); SI conversion happens in the builders that
take an :class:`RflexConfig` and in the driver. Every multi-byte field is big-endian (§2.3).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from core.limits import BATTERY_READING_V, as_float
from core.rflex_config import RflexConfig
from drivers.rflex.framing import Frame, encode


class Port(IntEnum):
    """§3 ports."""

    SYS = 1
    MOT = 2
    SONAR = 4
    DIO = 5


class SysOp(IntEnum):
    """§3 SYS opcodes."""

    STATUS = 1


class MotOp(IntEnum):
    """§3 MOT opcodes used here."""

    AXIS_SET_DIR = 7
    SET_DEFAULTS = 10
    BRAKE_SET = 11
    BRAKE_RELEASE = 12
    SYSTEM_REPORT = 33
    SYSTEM_REPORT_REQ = 34


class SonarOp(IntEnum):
    """§3 SONAR opcodes used here."""

    RUN = 0
    REPORT = 2


class DioOp(IntEnum):
    """§3 DIO opcodes used here."""

    REPORTS_REQ = 0
    REPORT = 1


class Axis(IntEnum):
    """§3: motion axes."""

    TRANSLATION = 0
    ROTATION = 1


SONAR_ID = 4  # §2.1: hosts send ID 0 except sonar commands, which carry 4
SONAR_ON = 2  # §4.5 mode byte
BOTH_AXES = (1 << Axis.TRANSLATION) | (1 << Axis.ROTATION)  # §4.4 axis mask 3

_U32 = 0xFFFFFFFF


class PacketError(ValueError):
    """A frame with the right port and opcode but a layout that does not fit the packet (wrong LEN)."""


def _pack(layout: struct.Struct, packet: str, *values: object) -> bytes:
    """``layout.pack(*values)``, raising ValueError (naming ``packet``) for a value its field cannot hold.

    The last line of defence before the wire: a NaN, a float or a value beyond the field's size never becomes
    bytes. struct's own error is not a ValueError, and callers only expect ValueError.
    """
    try:
        return layout.pack(*values)
    except struct.error as exc:
        raise ValueError(f"{packet}: a field does not fit its wire size ({exc}): {values}") from None


def to_int32(value: int) -> int:
    """Reinterpret the low 32 bits of ``value`` as two's-complement (§2.3)."""
    return ((value + 0x80000000) & _U32) - 0x80000000


# --- Reports: base -> host -------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class MotionReport:
    """MOT_SYSTEM_REPORT (33), one per axis per period (§4.4). Counters in ticks, signed int32."""

    axis: int
    position: int  # axis 0: cumulative distance, axis 1: cumulative bearing (ticks)
    velocity: int = 0  # ticks/s, decoded like the positions; F found it unreliable
    acceleration: int = 0
    torque: int = 0
    timestamp: int = 0  # units unknown (§4.4)
    rv: int = 0  # unknown (§4.4)

    _LAYOUT = struct.Struct(">IIBiiii")

    def encode(self, ident: int = 0, *, escape: bool = False) -> bytes:
        data = _pack(self._LAYOUT, "MOT_SYSTEM_REPORT", self.rv & _U32, self.timestamp & _U32, self.axis,
                     to_int32(self.position), to_int32(self.velocity), to_int32(self.acceleration),
                     to_int32(self.torque))
        return encode(Port.MOT, MotOp.SYSTEM_REPORT, data, ident, escape=escape)

    @classmethod
    def decode(cls, frame: Frame) -> MotionReport:
        # Cross-check note: the public drivers read the known fields of any longer report; rejecting all but LEN 25
        # would lose odometry completely on a firmware that sends more.
        if len(frame.data) < cls._LAYOUT.size:
            raise PacketError(f"MOT_SYSTEM_REPORT needs LEN >= {cls._LAYOUT.size}, got {len(frame.data)}")
        rv, ts, axis, pos, vel, acc, torque = cls._LAYOUT.unpack_from(frame.data)
        return cls(axis=axis, position=pos, velocity=vel, acceleration=acc, torque=torque, timestamp=ts, rv=rv)



_SONAR_RECORD = struct.Struct(">BH")  # §4.5: id, range (16-bit BE unsigned)


@dataclass(frozen=True, slots=True)
class SonarReport:
    """SONAR_REPORT (2): ``readings`` is ((id, raw range), ...) with id = 16 x bank + transducer (§4.5)."""

    readings: tuple[tuple[int, int], ...]
    timestamp: int = 0
    retval: int = 0

    def encode(self, ident: int = 0, *, escape: bool = False) -> bytes:
        data = struct.pack(">II", self.retval & _U32, self.timestamp & _U32)
        data += b"".join(_pack(_SONAR_RECORD, "SONAR_REPORT", sid, raw) for sid, raw in self.readings)
        return encode(Port.SONAR, SonarOp.REPORT, data, ident, escape=escape)

    @classmethod
    def decode(cls, frame: Frame) -> SonarReport:
        # §4.5: records are 3 bytes (id, range BE); the txt's "/2" is wrong, and C's off-by-one is avoided (§6.10).
        if len(frame.data) < 8 or (len(frame.data) - 8) % 3:
            raise PacketError(f"SONAR_REPORT needs LEN 8 + 3k, got {len(frame.data)}")
        retval, ts = struct.unpack_from(">II", frame.data)
        readings = tuple(_SONAR_RECORD.iter_unpack(frame.data[8:]))
        return cls(readings=readings, timestamp=ts, retval=retval)


_STATUS = struct.Struct(">IiB")  # §4.6: timestamp, raw voltage (stored in a signed int, §2.3), brake


@dataclass(frozen=True, slots=True)
class SystemStatus:
    """SYS_STATUS (1) reply (§4.6): raw voltage (volts = raw / 100 + offset) and the brake byte."""

    voltage_raw: int
    brake_on: bool
    timestamp: int = 0

    def encode(self, ident: int = 0, *, escape: bool = False) -> bytes:
        data = _pack(_STATUS, "SYS_STATUS", self.timestamp & _U32, to_int32(self.voltage_raw), int(self.brake_on))
        return encode(Port.SYS, SysOp.STATUS, data, ident, escape=escape)

    @classmethod
    def decode(cls, frame: Frame) -> SystemStatus:
        if len(frame.data) < 9:  # §4.6: LEN >= 9
            raise PacketError(f"SYS_STATUS reply needs LEN >= 9, got {len(frame.data)}")
        ts, raw, brake = _STATUS.unpack_from(frame.data)
        return cls(voltage_raw=raw, brake_on=bool(brake), timestamp=ts)

    def volts(self, config: RflexConfig) -> float | None:
        """Battery voltage (V), or None when there is no reading: raw 0 (R/V report 0 for it, §4.6) or a value
        outside :data:`core.limits.BATTERY_READING_V` (a corrupted frame that slipped through the XOR, a broken
        offset)."""
        return None if self.voltage_raw == 0 else battery_volts(self.voltage_raw / 100.0 + config.power_offset_v)


def battery_volts(volts: object) -> float | None:
    """``volts`` as a battery reading (V) if it is a real number inside :data:`core.limits.BATTERY_READING_V`, else
    None: NaN, inf, negative and huge values never become a reading."""
    number = as_float(volts)
    return number if number is not None and BATTERY_READING_V.contains(number) else None


@dataclass(frozen=True, slots=True)
class DioReport:
    """DIO_REPORT (1), LEN >= 7 (§4.7): the 16-bit ``value`` of digital-IO ``address`` (bumpers at 0x40 and up)."""

    address: int
    value: int
    timestamp: int = 0

    _LAYOUT = struct.Struct(">IBH")

    def encode(self, ident: int = 0, *, escape: bool = False) -> bytes:
        data = _pack(self._LAYOUT, "DIO_REPORT", self.timestamp & _U32, self.address, self.value)
        return encode(Port.DIO, DioOp.REPORT, data, ident, escape=escape)

    @classmethod
    def decode(cls, frame: Frame) -> DioReport:
        # Like the odometry report: P reads the known fields and ignores any further bytes (P l.414-435).
        if len(frame.data) < cls._LAYOUT.size:
            raise PacketError(f"DIO_REPORT needs LEN >= {cls._LAYOUT.size}, got {len(frame.data)}")
        ts, address, value = cls._LAYOUT.unpack_from(frame.data)
        return cls(address=address, value=value, timestamp=ts)


Report = MotionReport | SonarReport | SystemStatus | DioReport


def decode_report(frame: Frame) -> Report | None:
    """The report a base -> host frame carries, or None for packets this driver does not use.

    Raises PacketError for a known packet with a wrong length.
    """
    key = (frame.port, frame.opcode)
    if key == (Port.MOT, MotOp.SYSTEM_REPORT):
        return MotionReport.decode(frame)
    if key == (Port.SONAR, SonarOp.REPORT):
        return SonarReport.decode(frame)
    if key == (Port.SYS, SysOp.STATUS) and frame.data:
        return SystemStatus.decode(frame)
    if key == (Port.DIO, DioOp.REPORT):
        return DioReport.decode(frame)
    return None


# --- Commands: host -> base ------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class AxisVelocity:
    """MOT_AXIS_SET_DIR (7), LEN 14 (§4.3): velocity magnitude, acceleration, torque, direction (1 = forwards)."""

    axis: int
    magnitude: int
    acceleration: int
    torque: int
    direction: int

    _LAYOUT = struct.Struct(">BIIIB")

    def encode(self) -> bytes:
        if self.axis not in (Axis.TRANSLATION, Axis.ROTATION) or self.direction not in (0, 1):
            raise ValueError(f"MOT_AXIS_SET_DIR: axis must be 0/1 and direction 0/1, got {self.axis}/{self.direction}")
        data = _pack(self._LAYOUT, "MOT_AXIS_SET_DIR", self.axis, self.magnitude, self.acceleration, self.torque,
                     self.direction)
        return encode(Port.MOT, MotOp.AXIS_SET_DIR, data)

    @classmethod
    def decode(cls, frame: Frame) -> AxisVelocity:
        if len(frame.data) != cls._LAYOUT.size:
            raise PacketError(f"MOT_AXIS_SET_DIR needs LEN {cls._LAYOUT.size}, got {len(frame.data)}")
        return cls(*cls._LAYOUT.unpack(frame.data))

    @property
    def signed_velocity(self) -> int:
        """The commanded velocity in ticks/s with the direction applied."""
        return self.magnitude if self.direction else -self.magnitude



@dataclass(frozen=True, slots=True)
class OdometryRequest:
    """MOT_SYSTEM_REPORT_REQ (34), LEN 8 (§4.4): period (believed µs) and axis mask; 0/0 is off."""

    period: int
    mask: int

    _LAYOUT = struct.Struct(">II")

    def encode(self) -> bytes:
        return encode(Port.MOT, MotOp.SYSTEM_REPORT_REQ, _pack(self._LAYOUT, "MOT_SYSTEM_REPORT_REQ", self.period,
                                                               self.mask))

    @classmethod
    def decode(cls, frame: Frame) -> OdometryRequest:
        if len(frame.data) != cls._LAYOUT.size:
            raise PacketError(f"MOT_SYSTEM_REPORT_REQ needs LEN 8, got {len(frame.data)}")
        return cls(*cls._LAYOUT.unpack(frame.data))


@dataclass(frozen=True, slots=True)
class DioRequest:
    """DIO_REPORTS_REQ (0), LEN 4 (§4.7): the report period (believed µs, like odometry's); 0 is off."""

    period: int

    _LAYOUT = struct.Struct(">I")

    def encode(self) -> bytes:
        return encode(Port.DIO, DioOp.REPORTS_REQ, _pack(self._LAYOUT, "DIO_REPORTS_REQ", self.period))

    @classmethod
    def decode(cls, frame: Frame) -> DioRequest:
        if len(frame.data) != cls._LAYOUT.size:
            raise PacketError(f"DIO_REPORTS_REQ needs LEN 4, got {len(frame.data)}")
        return cls(*cls._LAYOUT.unpack(frame.data))


_SONAR_RUN = struct.Struct(">IIIB")  # §4.5: echo, ping and set delays (µs), mode


@dataclass(frozen=True, slots=True)
class SonarRun:
    """SONAR_RUN (0), port 4, ID 4, LEN 13 (§4.5): delays in µs and the mode (2 = on, 0 = off)."""

    echo_delay: int
    ping_delay: int
    set_delay: int
    mode: int

    def encode(self) -> bytes:
        data = _pack(_SONAR_RUN, "SONAR_RUN", self.echo_delay, self.ping_delay, self.set_delay, self.mode)
        return encode(Port.SONAR, SonarOp.RUN, data, SONAR_ID)

    @classmethod
    def decode(cls, frame: Frame) -> SonarRun:
        if len(frame.data) != 13:
            raise PacketError(f"SONAR_RUN needs LEN 13, got {len(frame.data)}")
        return cls(*_SONAR_RUN.unpack(frame.data))


def avoid_escape_bytes(magnitude: int) -> int:
    """§2.4.2 workaround: move a rotational magnitude off values whose byte 2 or byte 0 (BE) is ``0x1B``.

    ``..1Bxx`` becomes ``..1C00`` if xx > 127 else ``..1AFF``; ``1Bxxxxxx`` becomes ``1C000000`` or ``1AFF0000``
    depending on bits 16-23. The change is at most 256 ticks on the low pair, i.e. < 0.004 rad/s on an ATRV-Mini.
    """
    if (magnitude >> 8) & 0xFF == 0x1B:
        magnitude = (magnitude & 0xFFFF0000) | (0x1C00 if magnitude & 0xFF > 127 else 0x1AFF)
    if (magnitude >> 24) & 0xFF == 0x1B:
        magnitude = 0x1C000000 if (magnitude >> 16) & 0xFF > 127 else 0x1AFF0000
    return magnitude


def esc_free(value: int) -> int:
    """``value`` nudged up until none of its four bytes is ``0x1B``; for constants such as accelerations.

    My inference from §2.4.2/§2.4.4, not a source's practice: the receiver seems to scan for ESC sequences, so a
    fixed field containing ``1B`` (0.7 m/s^2 x 194232 = 0x0002131B) risks the same misparse as the velocities.
    A few ticks/s^2 are immaterial for an acceleration.
    """
    # The smallest such value: bump the most significant 1B byte to 1C (no carry) and zero the bytes below it.
    for shift in (24, 16, 8, 0):
        if (value >> shift) & 0xFF == 0x1B:
            return (value >> shift << shift) + (1 << shift)
    return value


def _trans_acc(config: RflexConfig) -> int:
    return esc_free(round(config.trans_acc_mps2 * config.ticks_per_m))


def axis_velocity(axis: Axis, velocity_ticks: float, acceleration: int, torque: int) -> AxisVelocity:
    """One AXIS_SET_DIR packet for a signed velocity (ticks/s).

    The direction comes from the sign of the float *before* any integer conversion (§6.3, "unable to go
    backwards"); the magnitude is rounded and, on the rotational axis only, moved off 0x1B bytes (§2.4.2).
    """
    if not math.isfinite(velocity_ticks):
        raise ValueError(f"MOT_AXIS_SET_DIR: velocity must be finite, got {velocity_ticks!r} ticks/s")
    direction = 0 if velocity_ticks < 0 else 1  # §4.3: 1 if the commanded value >= 0
    magnitude = min(round(abs(velocity_ticks)), _U32)
    if axis == Axis.ROTATION:
        magnitude = avoid_escape_bytes(magnitude)
    return AxisVelocity(int(axis), magnitude, acceleration, torque, direction)


def velocity_commands(v_mps: float, omega_rps: float, config: RflexConfig) -> tuple[bytes, bytes]:
    """The translation packet, then the rotation packet (the order every driver uses, §4.3).

    ``v_mps`` forward speed (m/s), ``omega_rps`` turn rate (rad/s, counter-clockwise positive); both are clamped to
    the configured limits. A non-finite value raises ValueError: no clamp can bound NaN (``min(1.3, nan)`` is 1.3),
    and the driver must have refused such a command long before (:func:`drivers.robot.command_fault`).
    """
    if not (math.isfinite(v_mps) and math.isfinite(omega_rps)):
        raise ValueError(f"velocity_commands: v and omega must be finite, got {v_mps!r}, {omega_rps!r}")
    v = max(-config.max_v_mps, min(config.max_v_mps, v_mps))
    w = max(-config.max_omega_rps, min(config.max_omega_rps, omega_rps))
    trans = axis_velocity(Axis.TRANSLATION, v * config.ticks_per_m, _trans_acc(config),
                          esc_free(config.trans_torque))
    rot = axis_velocity(Axis.ROTATION, w * config.ticks_per_rad, esc_free(config.rot_acc_ticks),
                        esc_free(config.rot_torque))
    return trans.encode(), rot.encode()


def stop_commands(config: RflexConfig) -> tuple[bytes, bytes]:
    """Zero velocity on both axes at the stop accelerations (``config.stop_*``), for unramped stops.

    The acceleration field is what the base ramps with (§4.3), so a stop sent with a larger one comes to rest sooner.
    """
    trans = axis_velocity(Axis.TRANSLATION, 0.0, esc_free(round(config.stop_trans_acc_mps2 * config.ticks_per_m)),
                          esc_free(config.trans_torque))
    rot = axis_velocity(Axis.ROTATION, 0.0, esc_free(round(config.stop_rot_acc_rps2 * config.ticks_per_rad)),
                        esc_free(config.rot_torque))
    return trans.encode(), rot.encode()


def axis_init(config: RflexConfig) -> tuple[bytes, bytes]:
    """§4.1 init variant: velocity 0, torque 0, direction 0, with the accelerations, on both axes."""
    return (AxisVelocity(Axis.TRANSLATION, 0, _trans_acc(config), 0, 0).encode(),
            AxisVelocity(Axis.ROTATION, 0, esc_free(config.rot_acc_ticks), 0, 0).encode())


def brake(on: bool) -> bytes:
    """MOT_BRAKE_SET (11) if ``on`` else MOT_BRAKE_RELEASE (12), LEN 0 (§4.2)."""
    return encode(Port.MOT, MotOp.BRAKE_SET if on else MotOp.BRAKE_RELEASE)


def set_defaults() -> bytes:
    """MOT_SET_DEFAULTS (10), LEN 0 (§4.3); sent at start and stop by every driver."""
    return encode(Port.MOT, MotOp.SET_DEFAULTS)


def odometry(on: bool, config: RflexConfig) -> bytes:
    """Odometry streaming on (configured period, both axes) or off (period 0, mask 0) (§4.4)."""
    return OdometryRequest(config.odometry_period_us, BOTH_AXES).encode() if on else OdometryRequest(0, 0).encode()


def sonar(on: bool, config: RflexConfig) -> bytes:
    """Sonar on (configured delays, mode 2) or off (all zeros, mode 0) (§4.5)."""
    if not on:
        return SonarRun(0, 0, 0, 0).encode()
    return SonarRun(config.sonar_echo_delay_us, config.sonar_ping_delay_us, config.sonar_set_delay_us,
                    SONAR_ON).encode()


def dio(on: bool, config: RflexConfig) -> bytes:
    """Digital-IO (bumper) reports on at the configured period, or off (period 0) (§4.7, §4.1).

    Both with ID 0, as ROS sends them: Player sends the off request with ID 4 and CARMEN to the sonar port
    (§6.11), and hosts otherwise send ID 0 (§2.1).
    """
    return DioRequest(config.dio_period_us if on else 0).encode()


def status_request() -> bytes:
    """SYS_STATUS request, LEN 0 (§4.6)."""
    return encode(Port.SYS, SysOp.STATUS)


def startup_sequence(config: RflexConfig, *, release_brake: bool = True, sonar_on: bool = True) -> list[bytes]:
    """Start-up, after CARMEN (§4.1): odometry on, DIO (bumper) reports on, SET_DEFAULTS, brake release, axis init,
    sonar, status request.

    No handshake exists and nothing waits for a reply (§4.1); the caller paces the writes (§4.8).
    """
    frames = [odometry(True, config), dio(True, config), set_defaults()]
    if release_brake:
        frames.append(brake(False))
    frames += axis_init(config)
    if sonar_on:
        frames.append(sonar(True, config))
    frames.append(status_request())
    return frames


def shutdown_sequence(config: RflexConfig, *, set_brake: bool = True) -> list[bytes]:
    """Shutdown, after Player (§4.1): zero velocity (stop accelerations), brake set, SET_DEFAULTS, odometry off,
    DIO reports off, sonar off."""
    frames = list(stop_commands(config))
    if set_brake:
        frames.append(brake(True))
    frames += [set_defaults(), odometry(False, config), dio(False, config), sonar(False, config)]
    return frames
