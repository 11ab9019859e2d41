"""The constants of an rFLEX robot: one dataclass, with the ATRV-Mini's values (fact sheet §5) and where each is from.

:class:`RflexConfig` is the one shape of the robot's controller constants. A rig file's ``[robot]`` table is parsed
straight into it (``core.rig``; fields a rig does not set keep these defaults), the rFLEX driver and the simulated
base read it (``drivers.rflex``), and ``app.robots.sim_config`` derives one from a scene's robot. Ticks and
controller units appear only here, in the rig parser and inside drivers/rflex; everything at the API is SI
(m, rad, s, V).

Every constant must fit the rFLEX frame field it is sent in (:func:`wire_misfit`); the field sizes are stated here
because core may not import drivers, and tests/drivers/test_rflex_rig_bounds.py checks that drivers/rflex/protocol.py's
encoders fit exactly these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class ConstantError(ValueError):
    """A constant out of range: ``name`` is the field, ``reason`` one line; the message ``RflexConfig.NAME: REASON``."""

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"RflexConfig.{name}: {reason}")
        self.name = name
        self.reason = reason


#: MOT_AXIS_SET_DIR's velocity magnitude, acceleration and torque: 4-byte unsigned (fact sheet §4.3).
AXIS_FIELD_MAX = 2**32 - 1
#: MOT_SYSTEM_REPORT_REQ's period: 4-byte unsigned (§4.4).
ODOMETRY_PERIOD_MAX = 2**32 - 1
#: SONAR_REPORT's range: 2-byte unsigned (§4.5); a clamp above it is never reached.
SONAR_RANGE_MAX = 2**16 - 1
#: SONAR_REPORT's id is one byte, 16 x bank + transducer (§4.5): at most 16 banks.
SONAR_BANKS_MAX = 16
#: Below one tick per metre (radian) the odometry cannot resolve a metre and slow commands round to zero.
TICKS_MIN = 1.0


def wire_misfit(c: RflexConfig) -> tuple[str, str] | None:
    """The first constant that cannot fit its frame field, as (attribute name, one-line reason); None if all fit.

    An SI rate goes out as round(rate x ticks) in a 32-bit AXIS_SET_DIR field (§4.3); the ticks are blamed when
    even one unit per second would not fit, the rate otherwise. :class:`RflexConfig` refuses the same.
    """
    for name in ("ticks_per_m", "ticks_per_rad"):
        ticks = getattr(c, name)
        if not (math.isfinite(ticks) and ticks >= TICKS_MIN):
            return name, f"must be a finite number >= {TICKS_MIN:g} tick, got {ticks:g}"
    scaled = (("max_v_mps", "ticks_per_m", "velocity", "ticks/s"),
              ("trans_acc_mps2", "ticks_per_m", "acceleration", "ticks/s^2"),
              ("stop_trans_acc_mps2", "ticks_per_m", "acceleration", "ticks/s^2"),
              ("max_omega_rps", "ticks_per_rad", "velocity", "ticks/s"),
              ("stop_rot_acc_rps2", "ticks_per_rad", "acceleration", "ticks/s^2"))
    for name, ticks_name, field, unit in scaled:
        rate, ticks = getattr(c, name), getattr(c, ticks_name)
        # round() would give 2**32 from AXIS_FIELD_MAX + 0.5 on (half to even); compared as floats, inf included.
        if not rate * ticks < AXIS_FIELD_MAX + 0.5:
            blame = ticks_name if ticks > AXIS_FIELD_MAX else name
            return blame, (f"{rate:g} x {ticks:g} ({ticks_name}) = {rate * ticks:.4g} {unit} does not "
                           f"fit the 32-bit {field} field of MOT_AXIS_SET_DIR (at most {AXIS_FIELD_MAX}, §4.3)")
    for name in ("rot_acc_ticks", "trans_torque", "rot_torque"):
        if getattr(c, name) > AXIS_FIELD_MAX:
            return name, (f"must fit the 32-bit field of MOT_AXIS_SET_DIR (at most {AXIS_FIELD_MAX}), "
                          f"got {getattr(c, name)}")
    if c.odometry_period_us > ODOMETRY_PERIOD_MAX:
        return "odometry_period_us", (f"must fit the 32-bit period of MOT_SYSTEM_REPORT_REQ (at most "
                                      f"{ODOMETRY_PERIOD_MAX} µs, §4.4), got {c.odometry_period_us}")
    if c.sonar_max_raw > SONAR_RANGE_MAX:
        return "sonar_max_raw", (f"must fit the 16-bit range of SONAR_REPORT (at most {SONAR_RANGE_MAX}, §4.5), "
                                 f"got {c.sonar_max_raw}")
    if len(c.sonar_banks) > SONAR_BANKS_MAX:
        return "sonar_banks", (f"at most {SONAR_BANKS_MAX} banks: a sonar id is one byte, 16 x bank + transducer "
                               f"(§4.5), got {len(c.sonar_banks)}")
    return None


@dataclass(frozen=True, slots=True)
class RflexConfig:
    """Constants of one rFLEX robot. Conversion factors must be calibrated per robot (§5.1, §6.6)."""

    # §5.1: V include/ATRVmini_config.h l.11/l.13 and vicos_ATRVMini.cfg l.15-16 ("Modified from Player config").
    # CARMEN's stock table gives 139654.7 / 49784.5 instead; the UMass robot has a custom drive train.
    ticks_per_m: float = 194232.294147
    ticks_per_rad: float = 64501.69726
    # §4.3: only the translational acceleration is configurable; 0.7 m/s^2 is the ROS nodes' default
    # (V ATRVmini_node.cc l.81). Sent as m/s^2 x ticks_per_m.
    trans_acc_mps2: float = 0.7
    # §4.3: fixed values used by P/C/R/V (P rflex-info.h l.49-51), already in controller units.
    trans_torque: int = 30000
    rot_acc_ticks: int = 100000  # STD_ROT_ACC, about 1.55 rad/s^2 with ticks_per_rad above (§5.3)
    rot_torque: int = 35000
    # Stops that nobody ramped (the host watchdog's zero, E-STOP, shutdown) brake harder than the controller
    # accelerates, so a frozen or stopped runtime leaves the base at rest sooner. Our choice, not a source's:
    # 1.0 m/s^2 is the largest translational acceleration a driver sends (CARMEN, §4.3) and 2.6 rad/s^2 is U's
    # rot_acc (ATRV-Jr, U cfg/AtrvjrParams.cfg). CARMEN also decelerates with a separate value (§4.3). Check on the
    # real robot that the base neither skids nor pitches at these.
    stop_trans_acc_mps2: float = 1.0
    stop_rot_acc_rps2: float = 2.6
    # §5.3: no firmware limit is known; these are V ATRVmini_joy.cpp's "turbo" teleop values (l.206-207),
    # the fastest anyone drove an ATRV-Mini. Commands beyond them are clamped.
    max_v_mps: float = 1.3
    max_omega_rps: float = 1.5
    # §4.4: everyone sends 100000, believed to be microseconds (10 Hz); units unverified.
    odometry_period_us: int = 100000
    # §6.4: V discards position steps > 1.2 m per cycle; we bound steps by a speed instead, so a late report after
    # an outage is not thrown away. About twice max_v_mps/max_omega_rps: tight enough that a high-bit flip which
    # slips past the XOR checksum (e.g. bit 16 of the bearing, about 1 rad) is caught.
    odometry_max_speed_mps: float = 2.5
    odometry_max_rate_rps: float = 3.0
    # §4.1: Player, CARMEN and the ROS nodes all request the digital-IO report at 100000 (the odometry period).
    dio_period_us: int = 100000
    # §4.7: bumpers report on DIO addresses from 0x40 (B21r: one panel per address, its corners in the low 4 bits;
    # Magellan: bit-mapped at 0x40/0x41). No source gives the ATRV-Mini's layout: CONFIRM by pressing each bumper
    # and reading status().fault. Any of ``bumper_mask``'s bits set at a panel's address is a contact.
    bumper_panels: tuple[tuple[int, str], ...] = ((0x40, "front"), (0x41, "rear"))
    bumper_mask: int = 0x000F
    # §4.6: volts = raw / 100 + offset, offset 1.2 V in the ROS ATRV configs (V ATRVmini_config.h l.63).
    power_offset_v: float = 1.2
    # §5.2: ATRV-Mini raw sonar units per metre (1.55 per mm in Pcfg umass_ATRVMini.cfg; 1550 in V).
    sonar_raw_per_m: float = 1550.0
    # §5.2: V clamps at raw 3000 (about 1.94 m); CARMEN maps raw 32766 to "no echo" (§4.5).
    sonar_max_raw: int = 3000
    sonar_no_echo_raw: int = 32766
    # §4.5/§5.2: sonar timing for all robots (microseconds).
    sonar_echo_delay_us: int = 30000
    sonar_ping_delay_us: int = 0
    sonar_set_delay_us: int = 0
    # §5.2: UMass ATRV-Mini, 4 banks x 6 (Pcfg umass_ATRVMini.cfg l.20-27); ViCoS has 2 x 8. Confirm on your robot.
    sonar_banks: tuple[int, ...] = (6, 6, 6, 6)
    # §5.3: ATRV-Mini footprint (Pcfg umass_ATRVMini.cfg l.13-14).
    length_m: float = 0.63
    width_m: float = 0.54

    @property
    def rot_acc_rps2(self) -> float:
        """The fixed rotational acceleration in rad/s^2."""
        return self.rot_acc_ticks / self.ticks_per_rad

    def bumper_panel(self, address: int) -> str | None:
        """The name of the bumper panel at DIO ``address``, or None if it is not a bumper."""
        return next((name for a, name in self.bumper_panels if a == address), None)

    @property
    def sonar_ids(self) -> tuple[int, ...]:
        """Sonar ids, ``16 * bank + transducer`` (§4.5)."""
        return tuple(16 * bank + t for bank, count in enumerate(self.sonar_banks) for t in range(count))

    @property
    def sonar_max_range_m(self) -> float:
        """The largest range reported (m); farther echoes are clamped to it (§4.5)."""
        return self.sonar_max_raw / self.sonar_raw_per_m

    def __post_init__(self) -> None:
        for name in ("ticks_per_m", "ticks_per_rad", "trans_acc_mps2", "stop_trans_acc_mps2", "stop_rot_acc_rps2",
                     "max_v_mps", "max_omega_rps",
                     "odometry_max_speed_mps", "odometry_max_rate_rps", "sonar_raw_per_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConstantError(name, f"must be a positive number, got {value!r}")
        misfit = wire_misfit(self)
        if misfit is not None:
            raise ConstantError(*misfit)
        if not 0 < self.dio_period_us <= 0xFFFFFFFF:
            raise ConstantError("dio_period_us", f"must fit DIO_REPORTS_REQ's 32-bit period and be > 0 (0 is off), "
                                                 f"got {self.dio_period_us!r}")
        if any(not 0 <= address <= 0xFF for address, _ in self.bumper_panels) or not 0 < self.bumper_mask <= 0xFFFF:
            raise ConstantError("bumper_panels", f"the panels' addresses and bumper_mask must fit the DIO report's "
                                                 f"address byte and 16-bit value (§4.7), got {self.bumper_panels}, "
                                                 f"{self.bumper_mask:#x}")
        if any(not 0 < count <= 16 for count in self.sonar_banks):
            raise ConstantError("sonar_banks", f"must hold 1..16 transducers per bank, got {self.sonar_banks}")


ATRV_MINI = RflexConfig()
