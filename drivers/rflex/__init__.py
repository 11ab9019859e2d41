"""The rFLEX serial stack (RWI ATRV-Mini and kin) and its simulated twin on a pseudo-terminal.

- :mod:`~drivers.rflex.framing`: encode, checksum, the incremental resynchronising decoder (both receive families,
  linear time, at most one maximal frame buffered).
- :mod:`~drivers.rflex.protocol`: ports, opcodes, packets and command builders.
- :mod:`~drivers.rflex.odometry`: host-side integration of the cumulative counters.
- :class:`~core.rflex_config.RflexConfig`: the robot's constants (ATRV-Mini by default), defined in core so a rig
  file parses straight into it; re-exported here.
- :mod:`~drivers.rflex.driver`: ``RflexRobot``, the :class:`drivers.robot.Robot` over pyserial: refuses bad
  commands, latches bumper contacts, one driver per port.
- :mod:`~drivers.rflex.portlock`: the exclusive, holder-naming lock on a serial port.
- :mod:`~drivers.rflex.sim_base`: ``SimRflexBase``, a simulated base on ``os.openpty`` with fault injection
  (line faults, silence, unplug, a bumper contact).
"""

from core.rflex_config import ATRV_MINI, RflexConfig
from drivers.rflex.driver import RflexRobot, RflexStats
from drivers.rflex.sim_base import FaultConfig, SimRflexBase, SimRflexModel

__all__ = ["ATRV_MINI", "FaultConfig", "RflexConfig", "RflexRobot", "RflexStats", "SimRflexBase", "SimRflexModel"]
