"""rFLEX packets and command builders: velocity sign and magnitude, the 0x1B workaround, report round-trips,
start-up and shutdown sequences."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.rflex_config import ATRV_MINI, RflexConfig
from drivers.rflex.framing import Frame, FrameDecoder, encode
from drivers.rflex.protocol import (
    Axis,
    AxisVelocity,
    DioReport,
    DioRequest,
    MotionReport,
    MotOp,
    OdometryRequest,
    PacketError,
    Port,
    SonarReport,
    SonarRun,
    SystemStatus,
    avoid_escape_bytes,
    axis_velocity,
    decode_report,
    dio,
    esc_free,
    shutdown_sequence,
    startup_sequence,
    velocity_commands,
)


def _decode_one(wire: bytes):
    (frame,) = FrameDecoder().feed(wire)
    return frame


def _velocities(v: float, w: float, config: RflexConfig = ATRV_MINI) -> tuple[AxisVelocity, AxisVelocity]:
    trans, rot = velocity_commands(v, w, config)
    return AxisVelocity.decode(_decode_one(trans)), AxisVelocity.decode(_decode_one(rot))


def test_velocity_packets_are_translation_then_rotation_with_si_scaling() -> None:
    trans, rot = _velocities(0.5, -0.25)
    assert (trans.axis, rot.axis) == (0, 1)
    assert trans.magnitude == round(0.5 * ATRV_MINI.ticks_per_m) and trans.direction == 1
    assert rot.signed_velocity == -round(0.25 * ATRV_MINI.ticks_per_rad) and rot.direction == 0
    assert (trans.torque, rot.torque, rot.acceleration) == (30000, 35000, 100000)  # §4.3 fixed values


@pytest.mark.parametrize("value", [-1e-9, -1e-6, -2e-6, -0.4 / ATRV_MINI.ticks_per_m])
def test_small_negative_speed_keeps_backwards_direction(value: float) -> None:
    # §6.3 "unable to go backwards": the flag comes from the float's sign, not from int(value) == 0.
    trans, rot = _velocities(value, value)
    assert trans.direction == 0 and rot.direction == 0
    assert trans.magnitude == 0 and rot.magnitude == 0


def test_zero_and_positive_speeds_are_forwards() -> None:
    trans, rot = _velocities(0.0, 0.0)
    assert trans.direction == 1 and rot.direction == 1 and trans.magnitude == rot.magnitude == 0


def test_speeds_are_clamped_to_the_configured_limits() -> None:
    trans, rot = _velocities(10.0, -10.0)
    assert trans.magnitude == round(ATRV_MINI.max_v_mps * ATRV_MINI.ticks_per_m)
    assert rot.signed_velocity == -round(ATRV_MINI.max_omega_rps * ATRV_MINI.ticks_per_rad)


@pytest.mark.parametrize("raw, expected", [
    (0x00001B80, 0x00001C00),  # byte 2 is 1B, low byte > 127
    (0x00001B7F, 0x00001AFF),  # byte 2 is 1B, low byte <= 127
    (0x00001B00, 0x00001AFF),
    (0x1B800000, 0x1C000000),  # byte 0 is 1B, bits 16-23 > 127
    (0x1B10FFFF, 0x1AFF0000),
    (0x1B001B90, 0x1AFF0000),  # both
    (0x0000001B, 0x0000001B),  # the workaround only looks at bytes 0 and 2 (§2.4.2)
    (0x001B0000, 0x001B0000),
    (12345, 12345),
])
def test_rotation_0x1b_workaround(raw: int, expected: int) -> None:
    assert avoid_escape_bytes(raw) == expected
    rot = axis_velocity(Axis.ROTATION, float(raw), 0, 0)
    assert rot.magnitude == expected


def test_rotation_workaround_applies_to_a_real_speed_and_translation_is_not_altered() -> None:
    ticks = 0x1B40  # ~0.108 rad/s on an ATRV-Mini
    w = ticks / ATRV_MINI.ticks_per_rad
    _, rot = _velocities(0.0, -w)
    assert rot.magnitude == 0x1AFF and rot.direction == 0
    v = ticks / ATRV_MINI.ticks_per_m
    trans, _ = _velocities(v, 0.0)
    assert trans.magnitude == 0x1B40  # §2.4.2: the translational value is not altered


@given(st.floats(-2.0, 2.0, allow_nan=False))
def test_rotation_magnitude_never_has_1b_in_bytes_0_or_2(w: float) -> None:
    _, rot = _velocities(0.0, w)
    b = rot.magnitude.to_bytes(4, "big")
    assert b[0] != 0x1B and b[2] != 0x1B
    assert abs(rot.magnitude - round(abs(max(-1.5, min(1.5, w))) * ATRV_MINI.ticks_per_rad)) <= 256


def test_constant_fields_avoid_1b_bytes() -> None:
    # 0.7 m/s^2 x 194232 = 0x0002131B: the acceleration constant is nudged off the ESC byte.
    assert round(0.7 * ATRV_MINI.ticks_per_m) == 0x0002131B
    trans, _ = _velocities(0.3, 0.0)
    assert 0x1B not in trans.acceleration.to_bytes(4, "big")
    assert 0 < trans.acceleration - 0x0002131B < 4
    assert esc_free(100000) == 100000


def test_motion_report_round_trip_and_layout() -> None:
    report = MotionReport(axis=1, position=-123456789, velocity=-5, acceleration=7, torque=-9, timestamp=42, rv=3)
    wire = report.encode(9, escape=True)
    frame = _decode_one(wire)
    assert (frame.port, frame.opcode, frame.ident, len(frame.data)) == (Port.MOT, MotOp.SYSTEM_REPORT, 9, 25)
    assert len(report.encode()) == 34  # §4.4
    assert struct.unpack_from(">i", frame.data, 9)[0] == -123456789  # position at DATA offset 9 (§4.4)
    assert decode_report(frame) == report


def test_sonar_report_round_trip_uses_3_byte_records() -> None:
    report = SonarReport(readings=((0, 1550), (5, 32766), (16, 0x1B1B)), timestamp=77)
    frame = _decode_one(report.encode(escape=True))
    assert len(frame.data) == 8 + 3 * 3
    assert frame.data[8:11] == b"\x00\x06\x0e"  # id 0, range 1550 BE (C's off-by-one would read 00 06)
    assert decode_report(frame) == report


def test_system_status_round_trip_and_volts() -> None:
    status = SystemStatus(voltage_raw=2400, brake_on=True, timestamp=5)
    frame = _decode_one(status.encode())
    decoded = decode_report(frame)
    assert decoded == status
    assert decoded.volts(ATRV_MINI) == pytest.approx(25.2)
    assert SystemStatus(0, False).volts(ATRV_MINI) is None  # R/V's "0 V" is no reading


def test_wrong_length_reports_raise_packet_error_and_unknown_packets_are_ignored() -> None:
    with pytest.raises(PacketError):
        decode_report(Frame(Port.MOT, MotOp.SYSTEM_REPORT, bytes(24)))
    with pytest.raises(PacketError):
        decode_report(Frame(Port.SONAR, 2, bytes(9)))
    assert decode_report(Frame(Port.MOT, 7, bytes(3))) is None
    assert decode_report(Frame(Port.SYS, 1, b"")) is None  # the request form


def _ops(frames: list[bytes]) -> list[tuple[int, int]]:
    return [(f.port, f.opcode) for f in FrameDecoder().feed(b"".join(frames))]


def test_startup_sequence() -> None:
    assert _ops(startup_sequence(ATRV_MINI)) == [
        (2, 34), (5, 0), (2, 10), (2, 12), (2, 7), (2, 7), (4, 0), (1, 1)]
    assert _ops(startup_sequence(ATRV_MINI, release_brake=False, sonar_on=False)) == [
        (2, 34), (5, 0), (2, 10), (2, 7), (2, 7), (1, 1)]
    init = [AxisVelocity.decode(f) for f in FrameDecoder().feed(b"".join(startup_sequence(ATRV_MINI)))
            if f.opcode == 7 and f.port == 2]
    assert all(p.magnitude == 0 and p.torque == 0 and p.direction == 0 and p.acceleration > 0 for p in init)


def test_shutdown_sequence() -> None:
    assert _ops(shutdown_sequence(ATRV_MINI)) == [(2, 7), (2, 7), (2, 11), (2, 10), (2, 34), (5, 0), (4, 0)]
    frames = FrameDecoder().feed(b"".join(shutdown_sequence(ATRV_MINI)))
    assert frames[4].data == bytes(8)  # odometry off: period 0, mask 0
    assert frames[5].data == bytes(4)  # DIO reports off: period 0
    assert frames[6].data == bytes(13)  # sonar off: all zeros, mode 0


def test_config_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="ticks_per_m"):
        RflexConfig(ticks_per_m=0.0)
    assert ATRV_MINI.sonar_ids[:7] == (0, 1, 2, 3, 4, 5, 16)
    assert len(ATRV_MINI.sonar_ids) == 24


# Derived by hand from §2.1/§2.2 (not by the encoder): DIO port 5, opcode 0, ID 0, LEN 4, period BE, XOR, 1B 03.
# On: 05^00^00^04^00^01^86^A0 = 26. Off: 05^00^00^04 = 01.
DIO_ON_WIRE = "1B 02 05 00 00 04 00 01 86 A0 26 1B 03"
DIO_OFF_WIRE = "1B 02 05 00 00 04 00 00 00 00 01 1B 03"


def test_dio_requests_match_the_public_drivers_byte_for_byte() -> None:
    """§4.1: DIO reports on at period 100000 at start-up, off (period 0) at shutdown, ID 0 as ROS sends it."""
    assert dio(True, ATRV_MINI) == bytes.fromhex(DIO_ON_WIRE)
    assert dio(False, ATRV_MINI) == bytes.fromhex(DIO_OFF_WIRE)
    assert bytes.fromhex(DIO_ON_WIRE) in startup_sequence(ATRV_MINI)
    assert bytes.fromhex(DIO_OFF_WIRE) in shutdown_sequence(ATRV_MINI)
    assert DioRequest.decode(_decode_one(dio(True, ATRV_MINI))) == DioRequest(100000)


def test_dio_report_round_trip_and_longer_reports() -> None:
    report = DioReport(address=0x40, value=0x1B03, timestamp=9)
    frame = _decode_one(report.encode(4, escape=True))
    assert (frame.port, frame.opcode, len(frame.data)) == (Port.DIO, 1, 7)
    assert frame.data[4:7] == b"\x40\x1b\x03"  # timestamp(4), address(1), value(2 BE) (§4.7)
    assert decode_report(frame) == report
    longer = Frame(Port.DIO, 1, frame.data + b"\x99")
    assert decode_report(longer) == report
    with pytest.raises(PacketError):
        decode_report(Frame(Port.DIO, 1, frame.data[:6]))


@pytest.mark.parametrize("extra", [1, 7, 230])
def test_odometry_reports_longer_than_25_are_read(extra: int) -> None:
    """Cross-check note: the public drivers do not check the length; a longer report keeps its known fields."""
    report = MotionReport(axis=0, position=-77, velocity=5, timestamp=3)
    frame = _decode_one(report.encode())
    longer = Frame(frame.port, frame.opcode, frame.data + bytes(range(extra)), frame.ident)
    assert decode_report(_decode_one(encode(longer.port, longer.opcode, longer.data))) == report


@pytest.mark.parametrize("v, w", [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (0.0, -math.inf)])
def test_velocity_commands_refuse_non_finite_values(v: float, w: float) -> None:
    """``min(max_v, nan)`` is max_v: before, NaN drove the base at full speed. The builder now raises."""
    with pytest.raises(ValueError, match="finite"):
        velocity_commands(v, w, ATRV_MINI)
    with pytest.raises(ValueError, match="finite"):
        axis_velocity(Axis.TRANSLATION, v + w, 0, 0)


@pytest.mark.parametrize("packet", [
    AxisVelocity(0, 2**32, 0, 0, 1), AxisVelocity(0, 0, -1, 0, 1), AxisVelocity(1, 0, 0, 2**40, 1),
    AxisVelocity(0, math.nan, 0, 0, 1), AxisVelocity(0, 1.5, 0, 0, 1), AxisVelocity(2, 0, 0, 0, 1),
    AxisVelocity(0, 0, 0, 0, 2), OdometryRequest(2**32, 3), OdometryRequest(-1, 3), DioRequest(2**32),
    SonarRun(30000, 0, 0, 256), SonarReport(readings=((0, 2**16),)), DioReport(0x40, 2**16), DioReport(256, 0),
], ids=repr)
def test_encoders_refuse_values_their_fields_cannot_hold(packet) -> None:
    with pytest.raises(ValueError):
        packet.encode()


@given(st.integers(0, 2**32 - 1))
def test_esc_free_is_the_smallest_value_at_or_above_without_a_1b_byte(value: int) -> None:
    nudged = esc_free(value)
    assert 0x1B not in nudged.to_bytes(4, "big") and nudged >= value
    # Nothing in between is free of 1B bytes: the values skipped all share the 1B byte esc_free moved off.
    skipped = range(value, nudged)
    assert all(0x1B in x.to_bytes(4, "big") for x in (skipped[:50] if len(skipped) > 50 else skipped))
    assert all(0x1B in x.to_bytes(4, "big") for x in skipped[-50:])


@given(v=st.floats(allow_nan=True, allow_infinity=True), w=st.floats(allow_nan=True, allow_infinity=True))
def test_no_value_reaches_a_frame_beyond_the_limits(v: float, w: float) -> None:
    """What the driver lets through (command_fault) encodes within the limits; anything non-finite never encodes."""
    from core.messages import Command
    from drivers.robot import command_fault

    allowed = command_fault(Command(v, w, 0.0), ATRV_MINI.max_v_mps, ATRV_MINI.max_omega_rps) is None
    if not (math.isfinite(v) and math.isfinite(w)):
        assert not allowed
        with pytest.raises(ValueError):
            velocity_commands(v, w, ATRV_MINI)
        return
    trans, rot = _velocities(v, w)
    assert trans.magnitude <= round(ATRV_MINI.max_v_mps * ATRV_MINI.ticks_per_m)
    assert rot.magnitude <= round(ATRV_MINI.max_omega_rps * ATRV_MINI.ticks_per_rad) + 256  # + the 0x1B nudge
    if allowed:
        assert trans.signed_velocity == pytest.approx(v * ATRV_MINI.ticks_per_m, abs=1.0)
