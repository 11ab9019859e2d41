"""Property: whatever settings, poses and plans come in, no non-finite or out-of-limit velocity reaches a robot.

The whole command path, with hypothesis: settings changes (any value, NaN, inf, huge, wrong types) -> the pipeline's
validation -> plan -> decision tree -> unicycle -> the pipeline's last check -> the robot -> rFLEX frames on the
wire, decoded back. Every command the robot is sent is finite and inside the scene's limits, and every frame on the
wire carries a velocity inside the rFLEX config's limits.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.pipeline import ChangeSettings, Pipeline, SetTracking, Teleop
from app.robots import sim_config
from core.messages import Command, Pose2D
from core.scene import load_scene
from drivers.rflex.framing import FrameDecoder
from drivers.rflex.protocol import Axis, AxisVelocity, velocity_commands
from drivers.robot import RobotStatus
from drivers.sim.observations import SimulatedBearings
from drivers.sim.world import SimWorld

SCENE = load_scene("paper_room")
CONFIG = sim_config(SCENE)

hostile_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, -1.0, 1e9, 1e308, 0.05, 0.6, 1.5]),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.booleans(),
    st.text(max_size=4),
    st.none(),
)
setting_key = st.sampled_from(["c", "precision_goals", "clearance", "visibility_margin", "singular_band", "ordering",
                               "control_rate_hz", "plan_rate_hz", "no_such_key"])


class WireRobot:
    """A robot that records every command and turns it into rFLEX frames the way the driver does."""

    def __init__(self, world: SimWorld):
        self.world = world
        self.sent: list[Command] = []
        self.frames: list[bytes] = []
        self.pose_override: Pose2D | None = None

    def send(self, command: Command) -> None:
        self.sent.append(command)
        self.frames.extend(velocity_commands(command.v, command.omega, CONFIG))
        self.world.set_command(command)

    def pose(self) -> Pose2D | None:
        return self.pose_override if self.pose_override is not None else self.world.pose

    def status(self) -> RobotStatus:
        return RobotStatus(link_ok=True, message="wire robot")

    def clear_fault(self) -> None:
        pass

    def close(self) -> None:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    changes=st.lists(st.tuples(setting_key, hostile_number), min_size=1, max_size=4),
    pose=st.tuples(hostile_number, hostile_number, hostile_number),
    teleop=st.tuples(hostile_number, hostile_number),
)
def test_no_bad_velocity_reaches_the_robot_or_the_wire(changes, pose, teleop):
    world = SimWorld(SCENE)
    robot = WireRobot(world)
    pipeline = Pipeline(SCENE, robot, SimulatedBearings(world, 0.0, np.random.default_rng(0)),
                        truth=world.subject_position)
    t = 0.0
    for step in range(12):
        if step == 2:
            pipeline.submit(ChangeSettings(tuple(changes)))
        if step == 5 and all(isinstance(x, float) for x in pose):
            robot.pose_override = Pose2D(*pose)  # a corrupt odometry pose (NaN, inf, off the map)
        if step == 7:
            robot.pose_override = None
            v, w = (x if isinstance(x, (int, float)) and not isinstance(x, bool) else 0.0 for x in teleop)
            pipeline.submit(Teleop(float(v), float(w)) if abs(v) < 1e300 and abs(w) < 1e300 else Teleop(0.0, 0.0))
        if step == 9:
            pipeline.submit(SetTracking(True))
        pipeline.sense(t)
        pipeline.plan(t)
        pipeline.control(t, 0.1)
        for _ in range(5):
            world.step(0.02)
        t += 0.1
    limits = SCENE.robot
    for cmd in robot.sent:
        assert math.isfinite(cmd.v) and math.isfinite(cmd.omega), cmd
        assert abs(cmd.v) <= limits.max_speed + 1e-9 and abs(cmd.omega) <= limits.max_turn_rate + 1e-9, cmd
    s = pipeline.settings
    for key, limit_value in (("c", s.c), ("clearance", s.clearance), ("visibility_margin", s.visibility_margin)):
        assert math.isfinite(limit_value), key
    decoder = FrameDecoder()
    frames = decoder.feed(b"".join(robot.frames))
    assert len(frames) == len(robot.frames)
    for frame in frames:
        packet = AxisVelocity.decode(frame)
        if packet.axis == Axis.TRANSLATION:
            assert abs(packet.signed_velocity) <= CONFIG.max_v_mps * CONFIG.ticks_per_m + 1
        else:
            assert abs(packet.signed_velocity) <= CONFIG.max_omega_rps * CONFIG.ticks_per_rad + 2
