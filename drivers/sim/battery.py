"""A simulated battery that drains with use: the voltage both simulated bases report.

A modelling choice, not a measured pack: the open-circuit voltage falls linearly with the charge drawn, from
``full_v`` to ``empty_v`` over ``capacity_ah``; the current is an idle draw plus terms in the speed and the turn
rate; the terminal voltage sags by current x internal resistance while driving. The defaults are a 24 V lead-acid
pack in the range the fact sheet gives for the ATRV family (§4.6: Player counts 20 V as empty and 24 V as full;
ViCoS's bands reach 25.77 V). Pure: the caller passes the elapsed time and the base's velocities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BatterySpec:
    """Open-circuit volts when full and empty (V), capacity (Ah), idle draw (A), draw per m/s and per rad/s (A),
    internal resistance (ohm)."""

    full_v: float = 25.6
    empty_v: float = 21.0
    capacity_ah: float = 20.0
    idle_a: float = 1.5
    drive_a_per_mps: float = 10.0
    turn_a_per_radps: float = 4.0
    resistance_ohm: float = 0.05


class SimBattery:
    """One battery's state: the open-circuit voltage and the present current (see the module doc).

    ``volts`` starts the battery reading that many volts at idle (default: full). :meth:`set_volts` is the fault
    injection hook: the battery reads any finite value >= 0 at once (a test makes it low or flat); draining then
    continues from there.
    """

    def __init__(self, spec: BatterySpec = BatterySpec(), volts: float | None = None) -> None:
        self.spec = spec
        self._open_v = spec.full_v
        self._current_a = spec.idle_a
        if volts is not None:
            self.set_volts(volts)

    def set_volts(self, volts: float) -> None:
        """Make the battery read ``volts`` (V) at the present current; ValueError for a value that is not a finite
        number >= 0."""
        if isinstance(volts, bool) or not isinstance(volts, (int, float)) or not math.isfinite(volts) or volts < 0:
            raise ValueError(f"battery voltage must be a finite number >= 0 V, got {volts!r}")
        self._open_v = float(volts) + self._current_a * self.spec.resistance_ohm

    def drain(self, dt: float, v: float, omega: float) -> None:
        """Draw current for ``dt`` (s) at speed ``v`` (m/s) and turn rate ``omega`` (rad/s); a bad ``dt`` (negative,
        NaN) draws nothing and a bad velocity counts as idle."""
        spec = self.spec
        load = spec.drive_a_per_mps * abs(v) + spec.turn_a_per_radps * abs(omega)
        self._current_a = spec.idle_a + (load if math.isfinite(load) else 0.0)
        if not (dt > 0.0 and math.isfinite(dt)):
            return
        drawn_ah = self._current_a * dt / 3600.0
        volts_per_ah = (spec.full_v - spec.empty_v) / spec.capacity_ah
        self._open_v = max(0.0, self._open_v - drawn_ah * volts_per_ah)

    @property
    def volts(self) -> float:
        """The terminal voltage (V): open-circuit minus the sag of the present current."""
        return max(0.0, self._open_v - self._current_a * self.spec.resistance_ohm)
