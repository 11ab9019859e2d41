"""``viewpoint node robot|camera``: build a node from its flags, run it until SIGTERM or Ctrl-C.

A node needs the site's key (``--key-file`` or ``VIEWPOINT_SITE_KEY``), its endpoints, and in simulation the
shared simulation epoch: ``--sim-epoch UNIX_S``, or by default the epoch of the first node of the same site and
scene heard within :data:`EPOCH_WAIT_S` (their heartbeats carry it), or else the node's own start time. So nodes
started one after another walk the same person without being told when the run began.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.net.camera import CameraNode
from app.net.envelope import Message, SiteKey
from app.net.keys import Kind, Topic, check_name, every
from app.net.messages import Alive
from app.net.robot import RobotNode, Transport
from app.net.session import Bus, NetOptions, endpoints
from app.net.views import DEFAULT_VIEW_HZ, VIEW_WIDTH, ViewMaker
from core.errors import ViewpointError
from core.limits import Limit
from core.scene import Scene, load_scene
from drivers.robot import Robot

#: How long a node without ``--sim-epoch`` listens for its site's epoch (s).
EPOCH_WAIT_S = 1.0
#: How often a node logs the messages it refused (s), when it refused any.
REPORT_EVERY_S = 10.0

log = logging.getLogger("viewpoint.net")


def net_options(args: argparse.Namespace) -> NetOptions:
    """The session options of the ``--site``, ``--key-file``, ``--listen``, ``--connect``, ``--loopback-only`` flags."""
    return NetOptions(check_name("--site", args.site), SiteKey.load(args.key_file), endpoints(args.listen),
                      endpoints(args.connect), loopback_only=args.loopback_only)


def zenoh_options(args: argparse.Namespace) -> NetOptions | None:
    """The session options of a console or headless run with ``--zenoh``, None without it."""
    return net_options(args) if getattr(args, "zenoh", False) else None


def add_zenoh_flags(p: argparse.ArgumentParser, bounded: Callable[[Limit], Callable[[str], float]],
                    limits: dict[str, Limit]) -> None:
    """``--zenoh``, ``--zenoh-wait`` and the session flags of a console or headless run."""
    p.add_argument("--zenoh", action="store_true",
                   help="run on the robot and camera nodes of a site over Zenoh (viewpoint node ...) instead of "
                        "simulating them here; the scene names the nodes (its robot, its stationary camera)")
    p.add_argument("--zenoh-wait", type=bounded(limits["zenoh_wait"]), default=5.0, metavar="S",
                   help=f"with --zenoh, wait this long for the robot node, {limits['zenoh_wait'].describe()} "
                        "(default: %(default)s)")
    add_net_flags(p)


def agree_epoch(bus: Transport, scene: str, wait: threading.Event, wait_s: float = EPOCH_WAIT_S) -> float | None:
    """The earliest simulation epoch (UNIX s) a node of this site running ``scene`` announces within ``wait_s``,
    or None."""
    heard: list[float] = []

    def alive(message: Message) -> None:
        beat: Alive = message.body
        if beat.scene == scene and beat.sim_epoch is not None:
            heard.append(beat.sim_epoch)
            wait.set()

    subscriptions = [bus.subscribe(every(bus.site, kind, Topic.ALIVE), Alive, alive) for kind in Kind]
    wait.wait(wait_s)
    for unsubscribe in subscriptions:
        unsubscribe()
    return min(heard) if heard else None


def _epoch(args: argparse.Namespace, bus: Transport, scene: Scene) -> float:
    if args.sim_epoch is not None:
        return float(args.sim_epoch)
    heard = agree_epoch(bus, scene.name, threading.Event())
    return heard if heard is not None else time.time()


def _serve(what: str, bus: Bus, run: Callable[[threading.Event], None]) -> int:
    """Run ``run(stop)`` on this thread until SIGTERM or Ctrl-C, then close the bus."""
    stop = threading.Event()

    def stop_on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = signal.signal(signal.SIGTERM, stop_on_signal)
    print(f"viewpoint: {what} on site {bus.site}: running", file=sys.stderr, flush=True)
    reporter = threading.Thread(target=report_refusals, args=(bus, stop), name="refusals", daemon=True)
    reporter.start()
    try:
        run(stop)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        bus.close()
    return 0


def report_refusals(bus: Transport, stop: threading.Event, every_s: float = REPORT_EVERY_S) -> None:
    """Every ``every_s`` until ``stop``, log one warning with the messages the bus refused since the last, if any:
    a node of another site or without the key on the same ports shows up here."""
    seen: Counter[str] = Counter()
    while not stop.wait(every_s):
        now = bus.rejected
        new = now - seen
        if new:
            log.warning("refused %s", ", ".join(f"{n} ({reason})" for reason, n in sorted(new.items())))
        seen = now


def _robot_of(scene: Scene, name: str) -> Scene:
    """``scene`` with robot ``name`` as its first robot (the one a simulated world drives)."""
    for spec in scene.robots:
        if spec.name == name:
            return replace(scene, robot=spec)
    raise ViewpointError(f"--name {name}: no robot of that name in {scene.name} "
                         f"(robots: {', '.join(r.name for r in scene.robots)})")


def run_robot_node(args: argparse.Namespace) -> int:
    """``viewpoint node robot``: the rig's rFLEX base with ``--rig``, else the simulated base of ``--scene``
    (``--robot sim``, or ``sim-rflex``: the same base behind the rFLEX driver on a pty, its own 0.5 s failsafe too)."""
    from app.robots import RobotKind, make_robot, make_world, robot_from_rig
    from core.messages import Pose2D
    from core.rig import load_rig

    options = net_options(args)
    robot: Robot
    if args.rig is not None:
        rig = load_rig(str(args.rig))
        scene = rig.run_scene()
        name = check_name("--name", args.name or scene.robot.name)
        start = scene.robot
        robot, world = robot_from_rig(rig, initial_pose=Pose2D(start.start[0], start.start[1], start.yaw)), None
    else:
        scene = load_scene(args.scene)
        name = check_name("--name", args.name or scene.robot.name)
        scene = _robot_of(scene, name)
        kind = RobotKind.parse(args.robot)
        world = make_world(kind, scene)
        robot, _ = make_robot(kind, world, seed=args.seed)
    try:
        bus = Bus(options, name)
    except BaseException:
        robot.close()
        raise
    try:
        epoch = _epoch(args, bus, scene) if world is not None else None
        node = RobotNode(bus, name, robot, scene=scene.name, world=world, sim_epoch=epoch)
        return _serve(f"robot node {name} ({scene.name}, sim epoch {epoch})", bus, node.run)
    finally:
        robot.close()


def run_camera_node(args: argparse.Namespace) -> int:
    """``viewpoint node camera``: one simulated camera of ``--scene`` (a stationary camera's name, or a robot's name
    for the camera on that robot)."""
    from drivers.sim.world import SimWorld

    options = net_options(args)
    scene = load_scene(args.scene)
    name = check_name("--name", args.name)
    cameras = {c.name: c for c in scene.cameras}
    robots = {r.name: r for r in scene.robots}
    if name not in cameras and name not in robots:
        raise ViewpointError(f"--name {name}: neither a stationary camera nor a robot of {scene.name} "
                             f"(cameras: {', '.join(cameras)}; robots: {', '.join(sorted(robots))})")
    camera = cameras.get(name)
    height = camera.height if camera is not None else robots[name].camera_height
    views = ViewMaker(scene, height, args.seed) if args.view_hz > 0 else None
    bus = Bus(options, name)
    try:
        epoch = _epoch(args, bus, scene)
        world = SimWorld(scene)
        node = CameraNode(bus, name, world, origin=None if camera is None else camera.position,
                          yaw=0.0 if camera is None else camera.yaw, mount=name if camera is None else None,
                          sim_epoch=epoch, rng=np.random.default_rng(args.seed), views=views, view_hz=args.view_hz)
    except BaseException:
        bus.close()
        raise
    return _serve(f"camera node {name} ({scene.name}, sim epoch {epoch:.3f})", bus, node.run)


def add_node_parser(node: argparse.ArgumentParser, bounded: Callable[[Limit], Callable[[str], float]],
                    limits: dict[str, Limit]) -> None:
    """The ``node`` subcommand's own subcommands and flags (``bounded`` is the CLI's bounded-number type)."""
    from core.scene import DEFAULT_SCENE

    kinds = node.add_subparsers(dest="kind", required=True, metavar="KIND", parser_class=type(node))
    for kind, summary in (("robot", "drive a base for the pipeline over Zenoh (simulated, or the rig's rFLEX)"),
                          ("camera", "publish one camera's bearings and reduced views over Zenoh (simulated)")):
        p = kinds.add_parser(kind, help=summary, description=f"{summary}.")
        p.add_argument("--name", required=kind == "camera", default=None,
                       help="a robot of the scene (default: its first)" if kind == "robot" else
                            "a stationary camera of the scene, or a robot of it for the camera on that robot")
        p.add_argument("--scene", default=DEFAULT_SCENE, help="scene name or path (default: %(default)s)")
        if kind == "robot":
            from app.robots import ROBOT_KINDS

            p.add_argument("--robot", choices=ROBOT_KINDS, default="sim",
                           help="'sim' drives the simulated base directly; 'sim-rflex' through the rFLEX driver and "
                                "protocol on a pseudo-terminal (default: %(default)s)")
            p.add_argument("--rig", type=Path, default=None, help="a rig file: drive its rFLEX base instead")
        else:
            p.add_argument("--view-hz", type=bounded(limits["view_hz"]), default=DEFAULT_VIEW_HZ, metavar="HZ",
                           help=f"reduced JPEG views ({VIEW_WIDTH} px wide) published per second, "
                                f"{limits['view_hz'].describe()}, 0 for none (default: %(default)s)")
        add_net_flags(p)
        p.add_argument("--sim-epoch", type=bounded(limits["sim_epoch"]), default=None,
                       metavar="UNIX_S", help="the simulation's start (UNIX s), the same on every node of a run "
                                              "(default: the site's, heard from its nodes, or now)")
        p.add_argument("--seed", type=bounded(limits["seed"]), default=0,
                       help="random seed of the simulated noise (default: %(default)s)")
        p.set_defaults(func=run_robot_node if kind == "robot" else run_camera_node)


def add_net_flags(p: argparse.ArgumentParser, site_default: str | None = None) -> None:
    """``--site``, ``--key-file``, ``--listen``, ``--connect``, ``--loopback-only``: the same on nodes and consoles."""
    from app.net.keys import DEFAULT_SITE

    p.add_argument("--site", default=site_default or DEFAULT_SITE, help="the site's name (default: %(default)s)")
    p.add_argument("--key-file", type=Path, default=None, metavar="PATH",
                   help="the site's shared secret (a file only you may read; default: $VIEWPOINT_SITE_KEY)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="a Zenoh locator to listen on, e.g. tcp/0.0.0.0:7447; repeatable")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="a peer's Zenoh locator, e.g. tcp/192.168.1.20:7447; repeatable (no multicast scouting)")
    p.add_argument("--loopback-only", action="store_true", help="refuse any endpoint off 127.0.0.0/8 and ::1")
