"""Battery readings from SYS_STATUS: a frame with a bad checksum never becomes one, nor does a decoded voltage that is
NaN, negative, zero or huge. The simulated batteries drain with motion and take a low voltage for fault injection."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from core.limits import BATTERY_READING_V
from core.rflex_config import ATRV_MINI
from drivers.rflex.framing import Family, FrameDecoder
from drivers.rflex.protocol import SystemStatus, battery_volts, decode_report, status_request, velocity_commands
from drivers.rflex.sim_base import SimRflexModel
from drivers.sim.battery import BatterySpec, SimBattery

INT32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
FAMILIES = st.sampled_from([Family.AUTO, Family.LENGTH, Family.ESCAPE])


def _replies(wire: bytes, family: Family) -> list[SystemStatus]:
    return [r for r in map(decode_report, FrameDecoder(family).feed(wire)) if isinstance(r, SystemStatus)]


@given(INT32, st.booleans(), st.integers(min_value=1, max_value=255), st.booleans(), FAMILIES)
def test_a_status_reply_with_a_bad_checksum_is_never_read(raw: int, brake: bool, flip: int, escape: bool,
                                                          family: Family) -> None:
    status = SystemStatus(raw, brake, timestamp=7)
    wire = status.encode(3, escape=escape)
    # The length family does not un-stuff: it rejects a stuffed frame even with a good checksum.
    assume(not (family is Family.LENGTH and escape and b"\x1b" in wire[2:-2]))
    assert _replies(wire, family) == [status]
    # Split off the checksum: the byte before ESC ETX, or ESC 00 when the base stuffed a checksum of 0x1B.
    head = wire[:-2]
    if escape and head.endswith(b"\x1b\x00"):
        head, checksum = head[:-2], 0x1B
    else:
        head, checksum = head[:-1], head[-1]

    def framed(value: int) -> bytes:  # stuffed as the base would, so only the checksum's value differs
        return head + (b"\x1b\x00" if escape and value == 0x1B else bytes([value])) + b"\x1b\x03"

    assert framed(checksum) == wire
    assert _replies(framed(checksum ^ flip), family) == []


@given(INT32, st.integers(min_value=0, max_value=8 * 9 - 1))
def test_one_flipped_bit_in_port_id_opcode_length_or_data_is_never_read(raw: int, bit: int) -> None:
    wire = bytearray(SystemStatus(raw, False, timestamp=9).encode(1))  # unescaped: one byte per field byte
    index = 2 + bit // 8  # from PORT (offset 2) through the data
    if index >= len(wire) - 3:
        return
    wire[index] ^= 1 << (bit % 8)
    assert _replies(bytes(wire), Family.LENGTH) == []


@given(INT32, st.floats(allow_nan=True, allow_infinity=True))
def test_a_decoded_voltage_is_a_reading_only_inside_the_bounds(raw: int, offset: float) -> None:
    volts = SystemStatus(raw, False).volts(replace(ATRV_MINI, power_offset_v=offset))
    if raw == 0:
        assert volts is None
    if volts is not None:
        assert math.isfinite(volts) and BATTERY_READING_V.contains(volts)
        assert volts == raw / 100.0 + offset


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, -24.0, 0.0, 0.5, 100.01, 1e6, 2**31 / 100.0,
                                   10**400, "24", None, True, [24.0]])
def test_battery_volts_refuses_what_is_no_reading(value: object) -> None:
    assert battery_volts(value) is None


@pytest.mark.parametrize("value", [1.0, 12.6, 24, 25.2, 100.0])
def test_battery_volts_accepts_plausible_readings(value: float) -> None:
    assert battery_volts(value) == float(value)


@pytest.mark.parametrize(("raw", "volts"), [(-2400, None), (0, None), (2**31 - 1, None), (1, 1.21), (2400, 25.2)])
def test_signed_raw_voltages_decode_and_only_plausible_ones_read(raw: int, volts: float | None) -> None:
    (status,) = _replies(SystemStatus(raw, True).encode(1), Family.AUTO)
    assert status.voltage_raw == raw
    assert status.volts(ATRV_MINI) == (None if volts is None else pytest.approx(volts))


# ---- the simulated batteries


def test_the_battery_drains_faster_with_speed_and_turn_rate() -> None:
    idle, driving, turning = SimBattery(), SimBattery(), SimBattery()
    for battery, v, omega in ((idle, 0.0, 0.0), (driving, 1.0, 0.0), (turning, 0.0, 1.0)):
        for _ in range(3600):
            battery.drain(1.0, v, omega)
        battery.drain(0.0, 0.0, 0.0)  # at rest again: compare open-circuit voltages, not the sag
    spec = BatterySpec()
    volts_per_ah = (spec.full_v - spec.empty_v) / spec.capacity_ah
    assert spec.full_v - idle.volts - spec.idle_a * spec.resistance_ohm == pytest.approx(spec.idle_a * volts_per_ah)
    assert driving.volts < turning.volts < idle.volts < spec.full_v


def test_the_sag_shows_while_drawing_current() -> None:
    battery = SimBattery(volts=24.0)
    assert battery.volts == pytest.approx(24.0)
    battery.drain(0.0, 1.0, 0.0)
    assert battery.volts == pytest.approx(24.0 - BatterySpec().drive_a_per_mps * BatterySpec().resistance_ohm)


def test_a_flat_battery_stays_at_zero() -> None:
    battery = SimBattery(volts=0.01)
    battery.drain(1e9, 1.0, 1.0)
    assert battery.volts == 0.0


@pytest.mark.parametrize("dt", [-1.0, math.nan, math.inf])
def test_a_bad_interval_draws_nothing(dt: float) -> None:
    battery = SimBattery(volts=24.0)
    battery.drain(dt, 0.0, 0.0)
    assert battery.volts == pytest.approx(24.0)


@pytest.mark.parametrize("velocity", [math.nan, math.inf])
def test_a_bad_velocity_counts_as_idle(velocity: float) -> None:
    battery = SimBattery(volts=24.0)
    battery.drain(10.0, velocity, velocity)
    assert math.isfinite(battery.volts) and 23.9 < battery.volts < 24.0


@pytest.mark.parametrize("volts", [math.nan, math.inf, -1.0, "24", True, None])
def test_fault_injection_refuses_a_voltage_that_is_no_voltage(volts: object) -> None:
    with pytest.raises(ValueError, match="finite number >= 0 V"):
        SimBattery().set_volts(volts)  # type: ignore[arg-type]


def _send(model: SimRflexModel, frames: list[bytes], now: float) -> list[bytes]:
    out: list[bytes] = []
    for frame in FrameDecoder().feed(b"".join(frames)):
        out += model.receive(frame, now)
    return out


def _reported_volts(model: SimRflexModel, now: float) -> float | None:
    (reply,) = _send(model, [status_request()], now)
    (status,) = _replies(reply, Family.AUTO)
    return status.volts(model.config)


def test_the_simulated_rflex_base_reports_a_battery_that_drains_as_it_drives() -> None:
    model = SimRflexModel(ATRV_MINI, battery_v=25.0, brake_on=False)
    assert _reported_volts(model, 0.0) == pytest.approx(25.0, abs=0.01)
    t = 0.0
    while t < 600.0:  # ten minutes at 0.8 m/s, commands re-sent as the watchdog would
        _send(model, list(velocity_commands(0.8, 0.0, ATRV_MINI)), t)
        t += 0.25
    model.advance_physics(t)
    driving = _reported_volts(model, t)
    assert driving is not None and driving < 25.0 - 0.3  # the sag at 9.5 A and ten minutes of charge
    model.battery_v = 22.5  # fault injection
    assert _reported_volts(model, t) == pytest.approx(22.5, abs=0.01)


@pytest.mark.parametrize("volts", [0.0, 1e9])
def test_the_simulated_rflex_base_encodes_any_battery_into_its_field(volts: float) -> None:
    model = SimRflexModel(ATRV_MINI, battery_v=volts)
    reading = _reported_volts(model, 0.0)
    assert reading is None or BATTERY_READING_V.contains(reading)
