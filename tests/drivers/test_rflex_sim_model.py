"""The simulated base without a pty or a clock: kinematics under acceleration limits, failsafe, brake, report
streams, and deterministic fault injection."""

from __future__ import annotations

import math

import pytest

from core.angles import wrap_angle
from core.messages import Pose2D
from core.rflex_config import ATRV_MINI
from drivers.rflex.framing import FrameDecoder
from drivers.rflex.odometry import OdometryIntegrator
from drivers.rflex.protocol import (
    DioReport,
    MotionReport,
    SonarReport,
    SystemStatus,
    brake,
    decode_report,
    dio,
    odometry,
    sonar,
    status_request,
    velocity_commands,
)
from drivers.rflex.sim_base import FaultConfig, FaultInjector, SimRflexModel


def _send(model: SimRflexModel, wires, now: float) -> list[bytes]:
    out = []
    for frame in FrameDecoder().feed(b"".join(wires)):
        out += model.receive(frame, now)
    return out


def _drive(model: SimRflexModel, v: float, w: float, t0: float, t1: float, rate: float = 10.0) -> list[bytes]:
    """Command (v, w) at ``rate`` Hz from t0 to t1, collecting everything the base sends."""
    out = []
    t = t0
    while t < t1 - 1e-9:
        out += _send(model, velocity_commands(v, w, ATRV_MINI), t)
        out += model.advance(t)
        t += 1.0 / rate
    out += model.advance(t1)
    return out


def _ready_model(**options) -> SimRflexModel:
    model = SimRflexModel(ATRV_MINI, **options)
    _send(model, [odometry(True, ATRV_MINI), brake(False)], 0.0)
    return model


def test_acceleration_limit_and_straight_line() -> None:
    model = _ready_model()
    _drive(model, 0.5, 0.0, 0.0, 0.5)
    v, _ = model.velocity()
    assert v == pytest.approx(0.35, abs=0.01)  # 0.7 m/s^2 for 0.5 s
    _drive(model, 0.5, 0.0, 0.5, 3.0)
    assert model.velocity()[0] == pytest.approx(0.5, abs=1e-4)  # commands are whole ticks/s
    ramp = 0.5 / 0.7
    expected = 0.5 * 0.7 * ramp**2 + 0.5 * (3.0 - ramp)
    assert model.true_pose().x == pytest.approx(expected, abs=0.01)
    assert model.true_pose().y == 0.0


def test_turning_in_place_uses_the_rotational_acceleration() -> None:
    model = _ready_model()
    _drive(model, 0.0, 1.0, 0.0, 3.0)
    ramp = 1.0 / ATRV_MINI.rot_acc_rps2
    assert model.true_pose().yaw == pytest.approx(wrap_angle(0.5 * ramp + (3.0 - ramp)), abs=0.01)
    assert (model.true_pose().x, model.true_pose().y) == (0.0, 0.0)


def test_failsafe_stops_the_base_when_commands_stop() -> None:
    model = _ready_model(failsafe_timeout_s=0.5)
    _drive(model, 0.3, 0.0, 0.0, 1.0)
    last_command = 0.9
    model.advance(last_command + 0.45)
    assert model.velocity()[0] == pytest.approx(0.3, abs=1e-4)  # still within the failsafe interval
    model.advance(last_command + 0.5 + 0.3 / 0.7 + 0.02)
    assert model.velocity() == (0.0, 0.0)


def test_brake_holds_the_base() -> None:
    model = SimRflexModel(ATRV_MINI)  # brake on at power-up
    _drive(model, 0.5, 0.5, 0.0, 1.0)
    assert model.true_pose() == Pose2D(0.0, 0.0, 0.0)
    _send(model, [brake(False)], 1.0)
    _drive(model, 0.5, 0.0, 1.0, 2.0)
    assert model.true_pose().x > 0.2
    _send(model, [brake(True)], 2.0)
    model.advance(2.01)
    assert model.velocity() == (0.0, 0.0)


def test_status_reply_reports_battery_and_brake() -> None:
    model = SimRflexModel(ATRV_MINI, battery_v=24.6, brake_on=True)
    (reply,) = _send(model, [status_request()], 0.0)
    status = decode_report(FrameDecoder().feed(reply)[0])
    assert isinstance(status, SystemStatus)
    assert status.volts(ATRV_MINI) == pytest.approx(24.6) and status.brake_on


def test_odometry_streams_one_report_per_axis_per_period_and_integrates_to_the_truth() -> None:
    model = _ready_model(initial_counters=(2**31 - 50_000, -2**31 + 10))  # both counters wrap during the drive
    out = _drive(model, 0.6, 0.4, 0.0, 4.0, rate=20.0)
    out += _drive(model, 0.0, 0.0, 4.0, 5.0, rate=20.0)  # come to rest, so the last reports see the final pose
    reports = [decode_report(f) for f in FrameDecoder().feed(b"".join(out))]
    motion = [r for r in reports if isinstance(r, MotionReport)]
    assert len(motion) == pytest.approx(2 * 50, abs=2)
    odo = OdometryIntegrator(ATRV_MINI)
    for r in motion:
        odo.update(r.axis, r.position, r.timestamp / 1000.0)  # the sim stamps reports in ms
    truth = model.true_pose()
    pose = odo.pose()
    assert pose.x == pytest.approx(truth.x, abs=0.03) and pose.y == pytest.approx(truth.y, abs=0.03)
    assert pose.yaw == pytest.approx(truth.yaw, abs=0.02)


def test_sonar_reports_use_the_callback_and_flag_no_echo() -> None:
    seen = []

    def source(sonar_id: int, pose: Pose2D) -> float:
        seen.append(sonar_id)
        return math.inf if sonar_id == 3 else 0.1 * sonar_id

    model = SimRflexModel(ATRV_MINI, sonar_source=source)
    assert model.advance(1.0) == []  # off by default
    _send(model, [sonar(True, ATRV_MINI)], 1.0)
    out = []
    t = 1.0
    while t < 2.0:
        out += model.advance(t)
        t += 0.01
    reports = [decode_report(f) for f in FrameDecoder().feed(b"".join(out))]
    readings = dict(pair for r in reports if isinstance(r, SonarReport) for pair in r.readings)
    assert set(readings) == set(ATRV_MINI.sonar_ids)
    assert readings[3] == ATRV_MINI.sonar_no_echo_raw
    assert readings[17] == round(1.7 * ATRV_MINI.sonar_raw_per_m)
    _send(model, [sonar(False, ATRV_MINI)], 2.0)
    assert model.advance(3.0) == []


def test_fault_injection_is_deterministic_for_a_seed() -> None:
    frames = [MotionReport(axis=i % 2, position=i * 1000).encode(i % 256) for i in range(500)]
    faults = FaultConfig(corrupt_rate=0.01, drop_rate=0.1)
    a, b, c = FaultInjector(7), FaultInjector(7), FaultInjector(8)
    out_a = [a.apply(f, faults) for f in frames]
    assert out_a == [b.apply(f, faults) for f in frames]
    assert out_a != [c.apply(f, faults) for f in frames]
    assert a.dropped == pytest.approx(50, abs=20)
    # Bit flips keep a frame's length; dropped frames come out empty and are skipped.
    sent = [(f, o) for f, o in zip(frames, out_a, strict=True) if o]
    flipped = sum(bin(x ^ y).count("1") for f, o in sent for x, y in zip(f, o, strict=True))
    sent_bytes = sum(len(o) for o in out_a)
    assert flipped / sent_bytes == pytest.approx(0.01, rel=0.3)


@pytest.mark.parametrize("corrupt_rate", [1e-3, 1e-2])
def test_recovery_at_a_corruption_rate_matches_the_probability_of_an_intact_frame(corrupt_rate: float) -> None:
    frames = [MotionReport(axis=i % 2, position=i * 977, timestamp=i).encode(i % 256, escape=True)
              for i in range(5000)]
    injector = FaultInjector(1)
    stream = b"".join(injector.apply(f, FaultConfig(corrupt_rate=corrupt_rate)) for f in frames)
    decoded = FrameDecoder().feed(stream)
    originals = dict.fromkeys(frames, True)
    recovered = sum(d.raw in originals for d in decoded)
    false_accepts = len(decoded) - recovered
    expected = sum((1 - corrupt_rate) ** len(f) for f in frames) / len(frames)
    assert recovered / len(frames) == pytest.approx(expected, abs=0.02)
    # The XOR checksum misses an even number of flips of the same bit: about 1 % of corrupted frames pass.
    assert false_accepts <= 0.02 * (len(frames) - recovered)
    print(f"\ncorrupt rate {corrupt_rate:g}/byte: {100 * recovered / len(frames):.1f} % of frames recovered "
          f"(intact: {100 * expected:.1f} %), {false_accepts} corrupted frames accepted")


def _dio_reports(wires: list[bytes]) -> list[DioReport]:
    return [r for r in map(decode_report, FrameDecoder().feed(b"".join(wires))) if isinstance(r, DioReport)]


def test_dio_reports_follow_the_request_and_a_change_goes_out_at_once() -> None:
    model = SimRflexModel(ATRV_MINI)
    model.set_bumper(0x0002)
    assert model.advance(1.0) == []  # nothing until the host asks (§4.7)
    _send(model, [dio(True, ATRV_MINI)], 1.0)
    first = _dio_reports(model.advance(1.0))  # the state at once, then every period
    assert [(r.address, r.value) for r in first] == [(0x40, 0x0002), (0x41, 0)]
    assert _dio_reports(model.advance(1.05)) == []
    assert len(_dio_reports(model.advance(1.11))) == 2
    model.set_bumper(0x0000)
    model.set_bumper(0x0001, 0x41)
    changed = _dio_reports(model.advance(1.12))  # mid-period: only the changed panels, at once
    assert [(r.address, r.value) for r in changed] == [(0x40, 0), (0x41, 0x0001)]
    assert _dio_reports(model.advance(1.15)) == []
    assert len(_dio_reports(model.advance(1.21))) == 2  # the periodic report of both panels
    _send(model, [dio(False, ATRV_MINI)], 1.25)
    model.set_bumper(0x0004)
    assert _dio_reports(model.advance(2.0)) == []


@pytest.mark.parametrize("value", [1.5, True, -1, 0x10000, "1"])
def test_set_bumper_refuses_values_a_dio_report_cannot_carry(value) -> None:
    with pytest.raises(ValueError, match="16 bits"):
        SimRflexModel(ATRV_MINI).set_bumper(value)
