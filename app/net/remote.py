"""The pipeline's set-up from the nodes of a site (``--zenoh``): a :class:`RemoteRobot` and :class:`RemoteBearings`.

``build_setup`` calls :func:`remote_setup` when ``SetupOptions.net`` is given. The pipeline is the one of every
other way of running; only its robot and bearing source are twins over the bus. The scene says which nodes play
which part: the robot node named like the scene's robot, the camera node named like its stationary camera, and the
camera node named like the robot (the camera on it). The set-up waits up to ``SetupOptions.net_wait_s`` for the
robot node (no pose, no pipeline); camera nodes may come and go (their gauges show it). In simulation the nodes
hold the world, so there is no ground truth here (``Setup.world`` is None).

A node that stops publishing is shown lost within 1 s: the robot's link within :data:`app.net.robot.LINK_TIMEOUT_S`
(the pipeline then ends tracking and holds the robot), each camera's gauge RED after :data:`CAMERA_RED_S`.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

from app.net.camera import RemoteBearings
from app.net.robot import RemoteRobot
from app.net.session import Bus
from core.errors import ViewpointError
from core.health import DEFAULT_HEALTH_LIMITS, Threshold
from core.scene import Scene

if TYPE_CHECKING:
    from app.setup import Setup, SetupOptions

#: The name a console or headless run uses on the bus (the sender of the robot's orders).
PIPELINE_NAME = "console"

#: A camera node unheard for longer than this (s) is RED ("lost"); AMBER after half of it. Below 1 s by two
#: control periods: the gauge is measured at sense steps and graded at control steps (10 Hz each by default).
CAMERA_RED_S = 0.8


def remote_setup(scene: Scene, options: SetupOptions) -> Setup:
    """The set-up of ``scene`` on the nodes of ``options.net``'s site. Raises a one-line ViewpointError when Zenoh
    cannot open or the robot node is not heard within ``options.net_wait_s``."""
    from app.observations import Observations
    from app.setup import BearingTap, Setup

    assert options.net is not None
    bus = Bus(options.net, PIPELINE_NAME)
    try:
        robot = RemoteRobot(bus, scene.robot.name)
        bearings = RemoteBearings(bus, scene.camera.name, scene.robot.name)
        deadline = time.monotonic() + options.net_wait_s
        while not robot.status().link_ok and time.monotonic() < deadline:
            time.sleep(0.05)
        if not robot.status().link_ok:
            raise ViewpointError(f"--zenoh: no robot node {scene.robot.name!r} heard on site {bus.site} within "
                                 f"{options.net_wait_s:g} s (start it with: viewpoint node robot --name "
                                 f"{scene.robot.name} ...)")
    except BaseException:
        bus.close()
        raise
    heard = ", ".join(f"{n} {'heard' if a < CAMERA_RED_S else 'not heard yet'}" for n, a in bearings.ages().items())
    camera_age = Threshold(CAMERA_RED_S / 2, CAMERA_RED_S)
    limits = replace(DEFAULT_HEALTH_LIMITS, stationary_camera_age_s=camera_age, mobile_camera_age_s=camera_age)
    note = f"zenoh site {bus.site}: robot node {scene.robot.name}; camera nodes {heard}"
    return Setup(scene, options, robot, BearingTap(bearings), None, Observations.REMOTE, notes=(note,),
                 closers=(bus.close,), health_limits=limits)
