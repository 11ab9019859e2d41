"""core/rflex_config.py states the rFLEX field sizes it checks robot constants against (core may not import drivers):
they must be exactly what drivers/rflex/protocol.py's encoders fit, and a rig at the limits must really encode."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import RigError
from core.rflex_config import (
    ATRV_MINI,
    AXIS_FIELD_MAX,
    ODOMETRY_PERIOD_MAX,
    SONAR_BANKS_MAX,
    SONAR_RANGE_MAX,
    RflexConfig,
    wire_misfit,
)
from core.rig import load_rig, parse_rig
from core.scene import SCENES_DIR
from drivers.rflex.framing import FrameDecoder
from drivers.rflex.protocol import (
    AxisVelocity,
    OdometryRequest,
    SonarReport,
    shutdown_sequence,
    startup_sequence,
    stop_commands,
    velocity_commands,
)

SHIPPED_RIG = SCENES_DIR / "rigs" / "atrv_mini.rig.toml"


@pytest.mark.parametrize("field", ["magnitude", "acceleration", "torque"])
def test_axis_fields_hold_exactly_axis_field_max(field: str) -> None:
    packet = AxisVelocity(0, 0, 0, 0, 1)
    dataclasses.replace(packet, **{field: AXIS_FIELD_MAX}).encode()
    with pytest.raises(ValueError):
        dataclasses.replace(packet, **{field: AXIS_FIELD_MAX + 1}).encode()


def test_odometry_period_holds_exactly_odometry_period_max() -> None:
    OdometryRequest(ODOMETRY_PERIOD_MAX, 3).encode()
    with pytest.raises(ValueError):
        OdometryRequest(ODOMETRY_PERIOD_MAX + 1, 3).encode()


def test_sonar_range_and_ids_hold_exactly_the_stated_sizes() -> None:
    last_id = 16 * (SONAR_BANKS_MAX - 1) + 15
    SonarReport(readings=((last_id, SONAR_RANGE_MAX),)).encode()
    with pytest.raises(ValueError):
        SonarReport(readings=((0, SONAR_RANGE_MAX + 1),)).encode()
    with pytest.raises(ValueError):
        SonarReport(readings=((last_id + 1, 0),)).encode()


def at_the_limits() -> RflexConfig:
    """Every rate x ticks exactly 2^32 - 1 ticks (per s or s^2), every integer field 2^32 - 1."""
    ticks = float(AXIS_FIELD_MAX)
    return dataclasses.replace(
        ATRV_MINI, ticks_per_m=ticks, ticks_per_rad=ticks, max_v_mps=1.0, trans_acc_mps2=1.0,
        stop_trans_acc_mps2=1.0, max_omega_rps=1.0, stop_rot_acc_rps2=1.0, rot_acc_ticks=AXIS_FIELD_MAX,
        trans_torque=AXIS_FIELD_MAX, rot_torque=AXIS_FIELD_MAX, odometry_period_us=ODOMETRY_PERIOD_MAX,
        sonar_max_raw=SONAR_RANGE_MAX, sonar_banks=(16,) * SONAR_BANKS_MAX)


def test_a_config_at_every_limit_encodes_every_frame_the_driver_sends() -> None:
    config = at_the_limits()
    assert wire_misfit(config) is None
    frames = [*startup_sequence(config), *velocity_commands(config.max_v_mps, -config.max_omega_rps, config),
              *stop_commands(config), *shutdown_sequence(config)]
    decoded = FrameDecoder().feed(b"".join(frames))
    assert len(decoded) == len(frames)
    trans, rot = (AxisVelocity.decode(f) for f in FrameDecoder().feed(b"".join(velocity_commands(1.0, -1.0, config))))
    assert trans.magnitude == AXIS_FIELD_MAX and rot.signed_velocity == -AXIS_FIELD_MAX


@pytest.mark.parametrize("change", [
    {"ticks_per_m": AXIS_FIELD_MAX + 1.0}, {"max_v_mps": 1.0 + 1e-9}, {"trans_acc_mps2": 1.0 + 1e-9},
    {"stop_trans_acc_mps2": 1.0 + 1e-9}, {"max_omega_rps": 1.0 + 1e-9}, {"stop_rot_acc_rps2": 1.0 + 1e-9},
    {"rot_acc_ticks": AXIS_FIELD_MAX + 1}, {"trans_torque": AXIS_FIELD_MAX + 1}, {"rot_torque": AXIS_FIELD_MAX + 1},
    {"odometry_period_us": ODOMETRY_PERIOD_MAX + 1}, {"sonar_max_raw": SONAR_RANGE_MAX + 1},
    {"sonar_banks": (1,) * (SONAR_BANKS_MAX + 1)},
], ids=lambda change: next(iter(change)))
def test_one_step_past_any_limit_is_refused_by_the_driver_config_too(change: dict) -> None:
    name = next(iter(change))
    with pytest.raises(ValueError, match=rf"^RflexConfig\.{name}: "):
        dataclasses.replace(at_the_limits(), **change)


def test_the_shipped_rig_becomes_a_driver_config() -> None:
    assert wire_misfit(load_rig(SHIPPED_RIG).robot) is None


ROBOT_NUMBERS = ["ticks_per_m", "ticks_per_rad", "trans_acc_mps2", "rot_acc_ticks", "trans_torque", "rot_torque",
                 "stop_trans_acc_mps2", "stop_rot_acc_radps2", "max_speed_mps", "max_turn_rate_radps",
                 "sonar_raw_per_m", "sonar_max_raw", "power_offset_v", "odometry_period_us"]


def _toml_number(value: float | int) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value)


@settings(max_examples=300, deadline=None)
@given(edits=st.dictionaries(st.sampled_from(ROBOT_NUMBERS),
                             st.floats(allow_nan=True, allow_infinity=True) | st.integers(-2**63, 2**63 - 1)
                             | st.sampled_from([0, 1, 2**16, 2**32 - 1, 2**32, 1e9, 4.3e9]),
                             min_size=1, max_size=4))
def test_a_rig_that_loads_never_crashes_the_driver(edits: dict) -> None:
    """Any numbers in [robot]: either one RigError line naming a robot field, or a config whose every frame
    encodes (start-up, full speed both ways, stops, shutdown)."""
    text = SHIPPED_RIG.read_text()
    for key, value in edits.items():
        text = re.sub(rf"^{key} = .*$", f"{key} = {_toml_number(value)}", text, count=1, flags=re.MULTILINE)
    try:
        rig = parse_rig(text, source=SHIPPED_RIG)
    except RigError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"{SHIPPED_RIG}: robot."), message
        return
    config = rig.robot
    frames = [*startup_sequence(config), *velocity_commands(config.max_v_mps, config.max_omega_rps, config),
              *velocity_commands(-config.max_v_mps, -config.max_omega_rps, config), *stop_commands(config),
              *shutdown_sequence(config)]
    assert len(FrameDecoder().feed(b"".join(frames))) == len(frames)
