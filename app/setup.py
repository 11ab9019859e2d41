"""The one set-up factory: the robot, the bearing source and (in simulation) the world a pipeline runs on.

Every way of running builds its set-up here, from the same typed options: ``viewpoint headless``, the console's
runtime (and every scene it loads), the benchmarks and the tests. The choices are enums (``RobotKind``,
``Observations``), parsed once from their names at the edge (``SetupOptions.parse``), with one error family
(``ViewpointError``, one line).

What a set-up is made of:

* ``robot``: the simulated base (``RobotKind.SIM``), the same base behind the rFLEX protocol on a pseudo-terminal
  (``SIM_RFLEX``), or, with a rig file, the real rFLEX base on the rig's serial port;
* ``bearings``: a :class:`BearingTap` around the bearing source, which keeps the last pair it produced (for the
  metrics and the recorder): simulated noisy true bearings, or the vision stage on two cameras (rendered in
  simulation, the rig's on hardware; ``vision`` is then that stage, whose ``status`` holds the camera views);
* ``world``: the simulated world, or None on hardware;
* ``map_changed``: the hook the pipeline calls with the operator's edited map, so edits reach the world (walls the
  robot can bump into, lines of sight) and the vision stage (the stationary ray is cut on the planner's map).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.health import frames_ok
from app.net.session import NetOptions
from app.observations import Observations
from app.pipeline import BearingSource, ObserverSource
from app.robots import RobotKind, make_robot, make_world, robot_from_rig
from app.vision import CAMERAS, FrameSource, VisionBearings, simulated_vision
from core.errors import ViewpointError
from core.health import DEFAULT_HEALTH_LIMITS, HealthLimits
from core.messages import Bearing, Pose2D
from core.rig import load_rig
from core.scene import Scene
from drivers.robot import Robot
from drivers.sim.observations import SimulatedBearings
from drivers.sim.world import SimWorld

if TYPE_CHECKING:
    from app.net.views import RemoteViews

#: Wraps a rendered camera (called with its name and the camera) before the vision stage sees it (tests).
CameraWrap = Callable[[str, FrameSource], FrameSource]


class BearingTap:
    """A BearingSource that passes another's bearings through and keeps the last (stationary, mobile) pair: the first
    stationary camera's and the first robot's (of a team's ``observe_all``, ``cameras`` being the number of stationary
    cameras, which come first)."""

    def __init__(self, inner: BearingSource, cameras: int = 1):
        self.inner = inner
        self.cameras = cameras
        self.last: tuple[Bearing | None, Bearing | None] = (None, None)

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        self.last = self.inner.step(robot_pose, now)
        return self.last

    def observe_all(self, poses: Sequence[Pose2D], now: float) -> tuple[Bearing | None, ...]:
        """Every observer's bearing (``app.pipeline.ObserverSource``); a ViewpointError (one line) if the inner
        source gives only the pair (the vision stage)."""
        if not isinstance(self.inner, ObserverSource):
            raise ViewpointError(f"{type(self.inner).__name__} gives one stationary and one robot bearing only")
        observed = self.inner.observe_all(poses, now)
        self.last = (observed[0], observed[self.cameras])
        return observed

    @property
    def frames_ok(self) -> tuple[bool, bool]:
        """The inner source's camera freshness (``app.health.CameraFreshness``), for the health gauges."""
        return frames_ok(self.inner)


@dataclass(frozen=True, slots=True)
class SetupOptions:
    """What to build: the robot kind, the bearing source, an optional rig file and the seed of the simulation.

    ``rig`` (a rig file) replaces the simulated robot and world by the rig's base and cameras (``robot`` is then
    ignored and the observations are always vision). ``cameras`` wraps each rendered camera (tests feed bad frames).
    ``net`` (``--zenoh``) replaces both by the robot and camera nodes of a site over Zenoh (``app.net.remote``),
    waiting up to ``net_wait_s`` for the robot node to be heard.
    """

    robot: RobotKind = RobotKind.SIM
    observations: Observations = Observations.SIMULATED
    rig: Path | None = None
    seed: int = 0
    cameras: CameraWrap | None = None
    net: NetOptions | None = None
    net_wait_s: float = 5.0

    @classmethod
    def parse(
        cls,
        robot: RobotKind | str = RobotKind.SIM,
        observations: Observations | str = Observations.SIMULATED,
        rig: str | Path | None = None,
        seed: int = 0,
        cameras: CameraWrap | None = None,
        net: NetOptions | None = None,
        net_wait_s: float = 5.0,
    ) -> SetupOptions:
        """Options from names (``--robot``, ``--observations``, ``--rig``); a one-line ViewpointError for a bad one.
        With ``net`` the observations are the camera nodes' (``Observations.REMOTE``)."""
        kind = Observations.REMOTE if net is not None else Observations.parse(observations)
        return cls(RobotKind.parse(robot), kind, None if rig is None else Path(rig), seed, cameras, net, net_wait_s)


@dataclass(frozen=True, slots=True)
class Setup:
    """What a pipeline drives: a robot and a bearing source, plus the simulated world when there is one.

    ``scene`` is the scene run (a rig's replaces the one asked for); ``observations`` says which bearing source is
    in use and ``vision`` is the vision stage when it is ``Observations.VISION``. ``robot`` and ``world`` are the
    scene's first robot and its world; ``extra_robots`` and ``extra_worlds`` the others' (``robots`` and ``worlds``
    all of them, in the scene's order; each simulated robot has a world of its own, sharing the map and the
    person's walk, see ``app.metrics.TeamTally`` for contacts between robots). ``notes`` are one-line remarks for
    the operator; ``closers`` run after the robot is closed (a rig's cameras). ``health_limits`` grade the health
    gauges (the rig's ``[health]`` table; the defaults in simulation). ``remote_views`` holds the camera nodes'
    latest views (``--zenoh`` only).
    """

    scene: Scene
    options: SetupOptions
    robot: Robot
    bearings: BearingTap
    world: SimWorld | None
    observations: Observations
    vision: VisionBearings | None = None
    notes: tuple[str, ...] = ()
    closers: tuple[Callable[[], None], ...] = ()
    health_limits: HealthLimits = DEFAULT_HEALTH_LIMITS
    extra_robots: tuple[Robot, ...] = ()
    extra_worlds: tuple[SimWorld, ...] = ()
    remote_views: RemoteViews | None = None

    @property
    def robots(self) -> tuple[Robot, ...]:
        return (self.robot, *self.extra_robots)

    @property
    def views(self) -> tuple[str | None, ...]:
        """Each observer's camera-view key in ``vision.status`` (``app.pipeline.ObserverState.view``); empty
        without the vision stage (no observer has an image)."""
        return CAMERAS if self.vision is not None else ()

    @property
    def worlds(self) -> tuple[SimWorld, ...]:
        """Every robot's simulated world (empty on hardware)."""
        return () if self.world is None else (self.world, *self.extra_worlds)

    @property
    def truth(self) -> Callable[[], tuple[float, float]] | None:
        """The simulated person's true position (world m), None on hardware."""
        return self.world.subject_position if self.world is not None else None

    @property
    def true_speed(self) -> Callable[[], float] | None:
        """The simulated base's true speed (m/s), for the console's speed plot; None on hardware."""
        world = self.world
        return (lambda: abs(world.v)) if world is not None else None

    def map_changed(self, occupied: np.ndarray) -> None:
        """Operator map edits (bool (ny, nx)) reach the simulated worlds and the vision stage's ray cut."""
        for world in self.worlds:
            world.occupied = occupied.copy()
        if self.vision is not None:
            self.vision.occupied = occupied

    def close(self) -> None:
        """Close the robots (each stops itself), then whatever else the set-up opened. Idempotent as the robots are."""
        try:
            for robot in self.robots:
                robot.close()
        finally:
            for close in self.closers:
                close()


def build_setup(scene: Scene, options: SetupOptions | None = None) -> Setup:
    """Build the robot, bearing source and world ``options`` ask for (default: the simulated base on simulated
    bearings). Raises ``ViewpointError`` (one line) for a rig that cannot be opened or a robot link that does not
    come up."""
    options = options if options is not None else SetupOptions()
    if options.net is not None:
        from app.net.remote import remote_setup

        return remote_setup(scene, options)
    if options.observations is Observations.REMOTE:
        raise ViewpointError("observations: 'remote' bearings come from camera nodes: give --zenoh")
    if options.rig is not None:
        return _rig_setup(options)
    notes: tuple[str, ...] = ()
    if options.observations is Observations.VISION and len(scene.robots) + len(scene.cameras) > 2:
        # The correspondence searches one robot's view along one stationary camera's ray (core.correspondence): a
        # team runs on simulated bearings, and the operator is told.
        notes = (f"vision runs one stationary camera and one robot: simulated bearings for the "
                 f"{len(scene.cameras)} cameras and {len(scene.robots)} robots of {scene.name}",)
        options = replace(options, observations=Observations.SIMULATED)
    world = make_world(options.robot, scene)
    worlds = [world] + [make_world(options.robot, replace(scene, robot=r)) for r in scene.extra_robots]
    robots: list[Robot] = []
    try:
        for w in worlds:
            robots.append(make_robot(options.robot, w, seed=options.seed)[0])
        base, extra = robots[0], tuple(robots[1:])
        if options.observations is Observations.VISION:
            vision, _, _ = simulated_vision(world, options.seed, cameras=options.cameras)
            return Setup(scene, options, base, BearingTap(vision), world, Observations.VISION, vision)
        rng = np.random.default_rng(options.seed)
        bearings = SimulatedBearings(world, scene.simulation.bearing_noise, rng, worlds[1:])
        return Setup(scene, options, base, BearingTap(bearings, len(scene.cameras)), world, Observations.SIMULATED,
                     notes=notes, extra_robots=extra, extra_worlds=tuple(worlds[1:]))
    except BaseException:
        for robot in robots:
            robot.close()
        raise


def _rig_setup(options: SetupOptions) -> Setup:
    """The real robot and cameras a rig file names, with the vision stage on the cameras."""
    from drivers.camera_opencv import OpenCVCamera

    assert options.rig is not None
    rig = load_rig(str(options.rig))
    scene = rig.run_scene()
    stationary = OpenCVCamera(rig.stationary.source, name="stationary")
    try:
        mobile = OpenCVCamera(rig.mobile.source, name="mobile")
    except BaseException:
        stationary.close()
        raise
    cameras = (stationary, mobile)
    try:
        base = robot_from_rig(rig, initial_pose=Pose2D(scene.robot.start[0], scene.robot.start[1], scene.robot.yaw))
    except BaseException:
        for camera in cameras:
            camera.close()
        raise
    vision = VisionBearings(
        scene,
        stationary,
        mobile,
        stationary_calibration=rig.stationary.calibration,
        mobile_calibration=rig.mobile.calibration,
    )
    note = f"rig {rig.name}: serial {rig.port}"
    return Setup(scene, options, base, BearingTap(vision), None, Observations.VISION, vision, (note,),
                 closers=tuple(c.close for c in cameras), health_limits=rig.health)
