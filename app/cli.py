"""The ``viewpoint`` command line: console, headless, bench, check-scene, check-rig.

User errors (``ViewpointError``) print one line on stderr and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from core.errors import ViewpointError
from core.scene import DEFAULT_SCENE, Ordering, load_scene


def _ordering(text: str) -> Ordering:
    aliases = {"p<|v": "precision_subject_to_visibility", "v<|p": "visibility_subject_to_precision",
               "v": "visibility_only", "p": "precision_only"}
    try:
        return Ordering(aliases.get(text, text))
    except ValueError:
        choices = ", ".join(o.value for o in Ordering)
        raise argparse.ArgumentTypeError(f"unknown ordering {text!r} (one of: {choices}; or p<|v, v<|p, v, p)")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _cmd_headless(args: argparse.Namespace) -> int:
    from app.headless import run_headless

    scene = load_scene(args.scene)
    summary = run_headless(
        scene,
        duration=args.duration,
        seed=args.seed,
        ordering=args.ordering,
        progress=not args.no_progress,
        observations=args.observations,
        robot=args.robot,
    )
    if args.json:
        print(json.dumps(summary))
    else:
        width = max(len(k) for k in summary)
        for key, value in summary.items():
            print(f"{key:<{width}}  {value}")
    return 0


def _cmd_check_scene(args: argparse.Namespace) -> int:
    for path in args.paths:
        scene = load_scene(path)
        g = scene.grid
        print(
            f"{path}: ok: {scene.name}, {g.nx}x{g.ny} cells of {g.resolution:g} m, {len(scene.obstacles)} obstacles, "
            f"{len(scene.subject.waypoints)} waypoints, ordering {scene.planner.ordering.value}"
        )
    return 0


def _cmd_check_rig(args: argparse.Namespace) -> int:
    from app.rig import check_rig

    results = check_rig(args.path, timeout_s=args.timeout)
    for result in results:
        print(result.line)
    return 0 if all(r.ok for r in results) else 2


def _cmd_bench(args: argparse.Namespace) -> int:
    from app.bench import run_benchmarks

    results = run_benchmarks(args.only, quick=args.quick)
    if args.json:
        print(json.dumps(results))
    return 0


def _cmd_console(args: argparse.Namespace) -> int:
    from app.console import serve

    return serve(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="viewpoint", description="Viewpoint control: planning, console, simulation.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    h = sub.add_parser("headless", help="run a scene on a simulated clock and print a summary")
    h.add_argument("--scene", default=DEFAULT_SCENE, help="scene name in static_scenes/ or a path (default: %(default)s)")
    h.add_argument("--duration", type=_positive, default=120.0, help="simulated seconds (default: %(default)s)")
    h.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    h.add_argument("--ordering", type=_ordering, default=None, help="override the scene's subject-to ordering")
    h.add_argument(
        "--observations",
        choices=("vision", "ideal"),
        default="vision",
        help="bearings from rendered camera images and correspondence, or ideal noisy bearings (default: %(default)s)",
    )
    h.add_argument(
        "--robot",
        choices=("sim", "sim-rflex"),
        default="sim",
        help="the simulated base directly, or through the rFLEX protocol on a pseudo-terminal (default: %(default)s)",
    )
    h.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    h.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    h.set_defaults(func=_cmd_headless)

    c = sub.add_parser("check-scene", help="validate scene files")
    c.add_argument("paths", nargs="+", metavar="PATH")
    c.set_defaults(func=_cmd_check_scene)

    r = sub.add_parser("check-rig", help="validate a rig file and probe its serial port and cameras")
    r.add_argument("path", metavar="PATH", help="the rig file (TOML), e.g. static_scenes/rigs/atrv_mini.rig.toml")
    r.add_argument("--timeout", type=_positive, default=3.0, metavar="S",
                   help="seconds to wait for the base's status and for each camera's first frame (default: %(default)s)")
    r.set_defaults(func=_cmd_check_rig)

    b = sub.add_parser("bench", help="run the benchmarks and print their figures")
    b.add_argument("only", nargs="*", help="benchmark modules to run (default: all)")
    b.add_argument("--quick", action="store_true", help="small sizes only (seconds, for smoke tests)")
    b.add_argument("--json", action="store_true", help="print the results as one JSON list on stdout")
    b.set_defaults(func=_cmd_bench)

    k = sub.add_parser("console", help="serve the browser operator console")
    k.add_argument("--scene", default=DEFAULT_SCENE, help="scene name or path (default: %(default)s)")
    k.add_argument("--host", default="127.0.0.1", help="interface to bind (default: %(default)s)")
    k.add_argument("--port", type=int, default=8080, help="port (default: %(default)s)")
    k.add_argument(
        "--robot",
        choices=("sim", "sim-rflex"),
        default="sim",
        help="simulated base, or the simulated base behind the rFLEX protocol on a pty (default: %(default)s)",
    )
    k.add_argument("--rig", default=None, help="a rig file (TOML): run on the real robot and cameras it names")
    k.add_argument(
        "--observations",
        choices=("vision", "ideal"),
        default="vision",
        help="in simulation: bearings from rendered images, or ideal bearings (default: %(default)s)",
    )
    k.set_defaults(func=_cmd_console)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ViewpointError as exc:
        print(f"viewpoint: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
