"""Rig files: the shipped ATRV-Mini rig loads with the fact sheet's constants; every bad file is one line naming the
file and the field."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from core.errors import RigError, SceneError
from core.health import HealthLimits, Threshold
from core.rflex_config import ATRV_MINI
from core.rig import load_rig, parse_rig
from core.scene import SCENES_DIR

SHIPPED_RIG = SCENES_DIR / "rigs" / "atrv_mini.rig.toml"


def test_shipped_rig_loads_with_the_fact_sheet_constants() -> None:
    rig = load_rig(SHIPPED_RIG)
    assert (rig.port, rig.baud) == ("/dev/ttyS1", 115200)
    r = rig.robot
    assert (r.ticks_per_m, r.ticks_per_rad) == (194232.294147, 64501.69726)  # §5.1 UMass custom drive train
    assert (r.trans_torque, r.rot_torque, r.rot_acc_ticks, r.trans_acc_mps2) == (30000, 35000, 100000, 0.7)
    assert (r.length_m, r.width_m, r.sonar_banks, r.sonar_raw_per_m) == (0.63, 0.54, (6, 6, 6, 6), 1550.0)
    assert (rig.stationary.source, rig.mobile.source) == ("/dev/video0", "/dev/video1")
    assert rig.stationary.calibration.donut is not None and rig.mobile.calibration.donut is not None
    assert rig.scene_path == SCENES_DIR / "paper_room.toml"
    scene = rig.run_scene()
    assert scene.camera.position == rig.stationary.position
    assert scene.robot.footprint == (0.63, 0.54)


def test_scene_discovery_never_sees_rig_files() -> None:
    """Scenes are static_scenes/*.toml (what tests, the CLI and the console glob); rigs live one folder down."""
    assert SHIPPED_RIG.is_file()
    assert all(not p.name.endswith(".rig.toml") for p in SCENES_DIR.glob("*.toml"))


def test_relative_paths_resolve_against_the_rig_folder(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "room.toml").write_text((SCENES_DIR / "paper_room.toml").read_text())
    text = SHIPPED_RIG.read_text().replace('scene = "paper_room"', 'scene = "maps/room.toml"')
    text = text.replace('source = "/dev/video1"', 'source = "clips/mobile.avi"')
    text = text.replace('source = "/dev/video0"', "source = 2")
    rig_path = tmp_path / "lab.rig.toml"
    rig_path.write_text(text)
    rig = load_rig(rig_path)
    assert rig.scene_path == tmp_path / "maps" / "room.toml"
    assert rig.mobile.source == str(tmp_path / "clips" / "mobile.avi")
    assert rig.stationary.source == 2
    url = text.replace("source = 2", 'source = "rtsp://10.0.0.5/cam"')
    assert parse_rig(url, source=rig_path).stationary.source == "rtsp://10.0.0.5/cam"


def _edit(pattern: str, replacement: str) -> str:
    text = SHIPPED_RIG.read_text()
    new = re.sub(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert new != text, pattern
    return new


BAD = [
    # (what, edit pattern, replacement, field named in the message)
    ("unknown top key", r"^name = ", "nmae = 1\nname = ", "nmae"),
    ("unknown robot key", r"^ticks_per_rad = ", "ticks_per_radian = 1\nticks_per_rad = ", "robot.ticks_per_radian"),
    ("missing port", r'^port = "/dev/ttyS1".*$', "", "serial.port"),
    ("empty port", r'^port = "/dev/ttyS1"', 'port = ""', "serial.port"),
    ("wrong baud", r"^baud = 115200", "baud = 9600", "serial.baud"),
    ("NUL in the port", r'^port = "/dev/ttyS1"', 'port = "/dev/tty\\\\u0000S1"', "serial.port"),
    ("newline in the port", r'^port = "/dev/ttyS1"', 'port = "/dev/ttyS1\\\\nFAIL"', "serial.port"),
    ("baud as string", r"^baud = 115200", 'baud = "115200"', "serial.baud"),
    ("ticks not a number", r"^ticks_per_m = .*$", 'ticks_per_m = "lots"', "robot.ticks_per_m"),
    ("negative ticks", r"^ticks_per_rad = .*$", "ticks_per_rad = -1.0", "robot.ticks_per_rad"),
    ("missing acceleration", r"^trans_acc_mps2 = .*$", "", "robot.trans_acc_mps2"),
    ("float torque", r"^trans_torque = .*$", "trans_torque = 3e4", "robot.trans_torque"),
    ("zero torque", r"^rot_torque = .*$", "rot_torque = 0", "robot.rot_torque"),
    ("torque beyond 32 bits", r"^rot_torque = .*$", "rot_torque = 5000000000", "robot.rot_torque"),
    ("bool speed", r"^max_speed_mps = .*$", "max_speed_mps = true", "robot.max_speed_mps"),
    ("footprint of 3", r"^footprint_m = .*$", "footprint_m = [0.63, 0.54, 0.4]", "robot.footprint_m"),
    ("zero footprint", r"^footprint_m = .*$", "footprint_m = [0.63, 0.0]", "robot.footprint_m"),
    ("empty banks", r"^sonar_banks = .*$", "sonar_banks = []", "robot.sonar_banks"),
    ("bank of 17", r"^sonar_banks = .*$", "sonar_banks = [6, 17]", "robot.sonar_banks"),
    ("missing cameras", r"^\[cameras\.mobile\]\nsource = .*$", "[cameras.mobile]", "cameras.mobile.source"),
    ("source as list", r'^source = "/dev/video0"', 'source = ["/dev/video0"]', "cameras.stationary.source"),
    ("negative index", r'^source = "/dev/video0"', "source = -1", "cameras.stationary.source"),
    ("missing position", r"^position_m = .*$", "", "cameras.stationary.position_m"),
    ("mobile has a pose", r'^source = "/dev/video1"', 'source = "/dev/video1"\nyaw_rad = 0.0',
     "cameras.mobile.yaw_rad"),
    ("camera outside the map", r"^position_m = .*$", "position_m = [9.0, 0.9]", "cameras.stationary.position_m"),
    ("camera in an obstacle", r"^position_m = .*$", "position_m = [3.8, 1.95]", "cameras.stationary.position_m"),
    ("bad direction", r"^direction = 1", "direction = 0", "cameras.stationary.calibration.direction"),
    ("zero width", r"^width = 1440", "width = 0", "cameras.stationary.calibration.width"),
    ("radii swapped", r"^r_inner = 60.0", "r_inner = 300.0", "cameras.stationary.calibration.donut.r_inner"),
    ("centre outside", r"^cx = 320.0", "cx = 700.0", "cameras.stationary.calibration.donut.cx"),
    ("unknown donut key", r"^cy = 240.0", "cy = 240.0\nradius = 3", "cameras.stationary.calibration.donut.radius"),
    ("missing scene", r'^scene = "paper_room"', 'scene = "nowhere.toml"', "scene"),
    # Constants that cannot fit the rFLEX frame fields they are sent in (issue 8, item 10).
    ("ticks 1e300", r"^ticks_per_m = .*$", "ticks_per_m = 1e300", "robot.ticks_per_m"),
    ("ticks inf", r"^ticks_per_rad = .*$", "ticks_per_rad = inf", "robot.ticks_per_rad"),
    ("ticks nan", r"^ticks_per_m = .*$", "ticks_per_m = nan", "robot.ticks_per_m"),
    ("ticks below one", r"^ticks_per_m = .*$", "ticks_per_m = 1e-300", "robot.ticks_per_m"),
    ("ticks zero", r"^ticks_per_rad = .*$", "ticks_per_rad = 0.0", "robot.ticks_per_rad"),
    ("ticks past 32 bits", r"^ticks_per_m = .*$", "ticks_per_m = 5e9", "robot.ticks_per_m"),
    ("acceleration 1e30", r"^trans_acc_mps2 = .*$", "trans_acc_mps2 = 1e30", "robot.trans_acc_mps2"),
    ("acceleration nan", r"^trans_acc_mps2 = .*$", "trans_acc_mps2 = nan", "robot.trans_acc_mps2"),
    ("negative acceleration", r"^trans_acc_mps2 = .*$", "trans_acc_mps2 = -0.7", "robot.trans_acc_mps2"),
    ("stop acceleration 1e30", r"^stop_trans_acc_mps2 = .*$", "stop_trans_acc_mps2 = 1e30",
     "robot.stop_trans_acc_mps2"),
    ("stop turn acceleration huge", r"^stop_rot_acc_radps2 = .*$", "stop_rot_acc_radps2 = 1e6",
     "robot.stop_rot_acc_radps2"),
    ("speed past 32 bits of ticks", r"^max_speed_mps = .*$", "max_speed_mps = 30000.0", "robot.max_speed_mps"),
    ("turn rate inf", r"^max_turn_rate_radps = .*$", "max_turn_rate_radps = inf", "robot.max_turn_rate_radps"),
    ("turn rate past 32 bits", r"^max_turn_rate_radps = .*$", "max_turn_rate_radps = 1e5",
     "robot.max_turn_rate_radps"),
    ("rot acc as a huge float", r"^rot_acc_ticks = .*$", "rot_acc_ticks = 1e30", "robot.rot_acc_ticks"),
    ("rot acc past 32 bits", r"^rot_acc_ticks = .*$", "rot_acc_ticks = 4294967296", "robot.rot_acc_ticks"),
    ("negative torque", r"^trans_torque = .*$", "trans_torque = -30000", "robot.trans_torque"),
    ("odometry period past 32 bits", r"^odometry_period_us = .*$", "odometry_period_us = 4294967296",
     "robot.odometry_period_us"),
    ("odometry period zero", r"^odometry_period_us = .*$", "odometry_period_us = 0", "robot.odometry_period_us"),
    ("odometry period nan", r"^odometry_period_us = .*$", "odometry_period_us = nan", "robot.odometry_period_us"),
    ("sonar clamp past 16 bits", r"^sonar_max_raw = .*$", "sonar_max_raw = 65536", "robot.sonar_max_raw"),
    ("17 sonar banks", r"^sonar_banks = .*$", "sonar_banks = [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]",
     "robot.sonar_banks"),
    ("battery offset nan", r"^power_offset_v = .*$", "power_offset_v = nan", "robot.power_offset_v"),
    ("negative battery offset", r"^power_offset_v = .*$", "power_offset_v = -1.2", "robot.power_offset_v"),
    ("scene not a string", r'^scene = "paper_room"', "scene = 3", "scene"),
    ("health amber above red", r"^odometry_age_s = .*$", "odometry_age_s = { amber = 2.0, red = 1.0 }",
     "health.odometry_age_s"),
    ("health amber equal to red", r"^latency_s = .*$", "latency_s = { amber = 0.2, red = 0.2 }", "health.latency_s"),
    ("health battery amber below red", r"^battery_v = .*$", "battery_v = { amber = 22.0, red = 23.0 }",
     "health.battery_v"),
    ("health age nan", r"^plan_age_s = .*$", "plan_age_s = { amber = nan, red = 5.0 }", "health.plan_age_s.amber"),
    ("health age negative", r"^fix_age_s = .*$", "fix_age_s = { amber = -1.0, red = 5.0 }", "health.fix_age_s.amber"),
    ("health age huge", r"^mobile_camera_age_s = .*$", "mobile_camera_age_s = { amber = 0.5, red = 1e300 }",
     "health.mobile_camera_age_s.red"),
    ("health battery inf", r"^battery_v = .*$", "battery_v = { amber = inf, red = 22.0 }", "health.battery_v.amber"),
    ("health limit a string", r"^latency_s = .*$", 'latency_s = { amber = "fast", red = 0.5 }',
     "health.latency_s.amber"),
    ("health gauge not a table", r"^latency_s = .*$", "latency_s = 0.5", "health.latency_s"),
    ("health unknown gauge", r"^latency_s = .*$", "latency = { amber = 0.1, red = 0.5 }", "health.latency"),
    ("health unknown limit", r"^latency_s = .*$", "latency_s = { amber = 0.1, red = 0.5, yellow = 0.3 }",
     "health.latency_s.yellow"),
]


@pytest.mark.parametrize("what, pattern, replacement, field", BAD, ids=[b[0] for b in BAD])
def test_bad_rig_is_one_line_naming_file_and_field(tmp_path: Path, what: str, pattern: str, replacement: str,
                                                    field: str) -> None:
    path = tmp_path / "bad.rig.toml"
    path.write_text(_edit(pattern, replacement))
    with pytest.raises(RigError) as info:
        load_rig(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}: "), message


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(RigError, match=r"missing\.rig\.toml: file not found$"):
        load_rig(tmp_path / "missing.rig.toml")
    broken = tmp_path / "broken.rig.toml"
    broken.write_text("name = [")
    with pytest.raises(RigError) as info:
        load_rig(broken)
    assert str(info.value).startswith(f"{broken}: not valid TOML: ") and "\n" not in str(info.value)


def test_a_broken_scene_is_the_scene_s_own_one_line_error(tmp_path: Path) -> None:
    (tmp_path / "room.toml").write_text('name = "room"\n')
    path = tmp_path / "lab.rig.toml"
    path.write_text(SHIPPED_RIG.read_text().replace('scene = "paper_room"', 'scene = "room.toml"'))
    with pytest.raises(SceneError) as info:
        load_rig(path)
    assert str(info.value).startswith(f"{tmp_path / 'room.toml'}: grid: ") and "\n" not in str(info.value)


def test_constants_at_the_field_limits_load(tmp_path: Path) -> None:
    """The bounds are the fields' sizes, not tighter: rate x ticks = 2^32 - 1 exactly and a 2^32 - 1 period load."""
    text = _edit(r"^ticks_per_m = .*$", "ticks_per_m = 4294967295.0")
    text = re.sub(r"^(max_speed_mps|trans_acc_mps2|stop_trans_acc_mps2) = .*$", r"\1 = 1.0", text, flags=re.MULTILINE)
    text = re.sub(r"^odometry_period_us = .*$", "odometry_period_us = 4294967295", text, flags=re.MULTILINE)
    text = re.sub(r"^sonar_max_raw = .*$", "sonar_max_raw = 65535", text, flags=re.MULTILINE)
    rig = parse_rig(text, source=SHIPPED_RIG)
    assert (rig.robot.ticks_per_m, rig.robot.max_v_mps, rig.robot.odometry_period_us) == (4294967295.0, 1.0,
                                                                                          4294967295)


def test_a_rig_parses_into_the_drivers_constants_and_the_shipped_one_is_the_atrv_mini() -> None:
    """One shape of the robot's constants: the rig's [robot] table is an RflexConfig, and what a rig does not set
    (DIO timing, bumper layout, odometry bounds) keeps the ATRV-Mini defaults the shipped rig states in full."""
    assert load_rig(SHIPPED_RIG).robot == ATRV_MINI


def test_a_constant_that_misses_its_frame_field_names_the_rig_key() -> None:
    text = re.sub(r"^max_speed_mps = .*$", "max_speed_mps = 1e9", SHIPPED_RIG.read_text(), flags=re.MULTILINE)
    with pytest.raises(RigError, match=rf"^{re.escape(str(SHIPPED_RIG))}: robot\.max_speed_mps: .*32-bit velocity"):
        parse_rig(text, source=SHIPPED_RIG)


def test_the_shipped_rig_states_the_default_health_thresholds() -> None:
    """The rig file documents the defaults it ships with; a rig without [health] gets the same."""
    rig = load_rig(SHIPPED_RIG)
    assert rig.health == HealthLimits()
    without = re.sub(r"^\[health\]\n(?:.*\n)*?(?=\[cameras)", "", SHIPPED_RIG.read_text(), flags=re.MULTILINE)
    assert "[health]" not in without
    assert parse_rig(without, source=SHIPPED_RIG).health == HealthLimits()


def test_health_thresholds_load_key_by_key() -> None:
    text = _edit(r"^odometry_age_s = .*$", "odometry_age_s = { red = 3.0 }")
    text = re.sub(r"^battery_v = .*$", "battery_v = { amber = 24.0, red = 23.5 }", text, flags=re.MULTILINE)
    health = parse_rig(text, source=SHIPPED_RIG).health
    assert health.odometry_age_s == Threshold(HealthLimits().odometry_age_s.amber, 3.0)
    assert health.battery_v == Threshold(24.0, 23.5, rising=False)
    assert health.latency_s == HealthLimits().latency_s
