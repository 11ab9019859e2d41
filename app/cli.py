"""The ``viewpoint`` command line: console, headless, bench, check-scene, check-rig.

User errors (``ViewpointError``) and bad flags print one line on stderr and exit with status 2, without a traceback.
Every numeric flag is checked against its entry in ``core.limits.CLI_LIMITS`` as it is parsed.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import re
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn
from urllib.parse import urlsplit

from core.errors import ViewpointError
from core.limits import CLI_LIMITS, Limit
from core.scene import DEFAULT_SCENE, Ordering, load_scene
from core.toml_fields import one_line


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (argparse's usage block wraps over several): the message and
    where to find the usage. The exit status stays argparse's 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, one_line(f"{self.prog}: error: {message} (see {self.prog} --help)") + "\n")


def _ordering(text: str) -> Ordering:
    aliases = {"p<|v": "precision_subject_to_visibility", "v<|p": "visibility_subject_to_precision",
               "v": "visibility_only", "p": "precision_only"}
    try:
        return Ordering(aliases.get(text, text))
    except ValueError:
        choices = ", ".join(o.value for o in Ordering)
        raise argparse.ArgumentTypeError(f"unknown ordering {text!r} (one of: {choices}; or p<|v, v<|p, v, p)")


def _bounded(limit: Limit) -> Callable[[str], float]:
    """An argparse type: a number (an integer for integer limits) inside ``limit``."""

    def parse(text: str) -> float:
        try:
            value = int(text) if limit.integer else float(text)
        except ValueError:
            kind = "an integer" if limit.integer else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, got {_quoted(text)}") from None
        problem = limit.problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(problem)
        return value

    return parse


def _quoted(text: str) -> str:
    return repr(text if len(text) <= 40 else text[:37] + "...")


#: One label of a host name (RFC 1123): letters, digits and inner hyphens, at most 63 characters.
_HOST_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?")


def _host(text: str) -> str:
    """An argparse type: an IPv4 or IPv6 address, or a syntactically valid host name (not looked up here)."""
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        pass
    labels = text[:-1].split(".") if text.endswith(".") else text.split(".")
    numeric = all(label.isdigit() for label in labels)  # 999.1.1.1 is a bad address, not a name
    if 0 < len(text) <= 253 and not numeric and all(_HOST_LABEL.fullmatch(label) for label in labels):
        return text
    raise argparse.ArgumentTypeError(f"expected an IP address or a host name, got {_quoted(text)}")


def _origin(text: str) -> str:
    """An argparse type: a web origin ``http(s)://host[:port]``, nothing more (no path, user or query)."""
    try:
        parts = urlsplit(text)
        ok = parts.scheme in ("http", "https") and bool(parts.hostname) and parts.path in ("", "/")
        ok = ok and not (parts.query or parts.fragment or parts.username) and (parts.port is None or parts.port > 0)
    except ValueError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"expected an origin such as https://robot.lab, got {_quoted(text)}")
    return text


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
    """Check every file given: one ``ok`` line on stdout or one error line on stderr each; 2 if any failed."""
    failed = False
    for path in args.paths:
        try:
            scene = load_scene(path)
        except ViewpointError as exc:
            _report(exc)
            failed = True
            continue
        g = scene.grid
        print(
            f"{path}: ok: {scene.name}, {g.nx}x{g.ny} cells of {g.resolution:g} m, {len(scene.obstacles)} obstacles, "
            f"{len(scene.subject.waypoints)} waypoints, ordering {scene.planner.ordering.value}"
        )
    return 2 if failed else 0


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
    parser = _Parser(prog="viewpoint", description="Viewpoint control: planning, console, simulation.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    h = sub.add_parser("headless", help="run a scene on a simulated clock and print a summary")
    h.add_argument("--scene", default=DEFAULT_SCENE, help="scene name in static_scenes/ or a path (default: %(default)s)")
    h.add_argument("--duration", type=_bounded(CLI_LIMITS["duration"]), default=120.0,
                   help=f"simulated seconds, {CLI_LIMITS['duration'].describe()} (default: %(default)s)")
    h.add_argument("--seed", type=_bounded(CLI_LIMITS["seed"]), default=0,
                   help=f"random seed, {CLI_LIMITS['seed'].describe()} (default: %(default)s)")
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
    r.add_argument("--timeout", type=_bounded(CLI_LIMITS["timeout"]), default=3.0, metavar="S",
                   help="seconds to wait for the base's status and for each camera's first frame, "
                        f"{CLI_LIMITS['timeout'].describe()} (default: %(default)s)")
    r.set_defaults(func=_cmd_check_rig)

    b = sub.add_parser("bench", help="run the benchmarks and print their figures")
    b.add_argument("only", nargs="*", help="benchmark modules to run (default: all)")
    b.add_argument("--quick", action="store_true", help="small sizes only (seconds, for smoke tests)")
    b.add_argument("--json", action="store_true", help="print the results as one JSON list on stdout")
    b.set_defaults(func=_cmd_bench)

    k = sub.add_parser("console", help="serve the browser operator console")
    k.add_argument("--scene", default=DEFAULT_SCENE, help="scene name or path (default: %(default)s)")
    k.add_argument("--host", type=_host, default="127.0.0.1",
                   help="interface to bind: an IP address or a host name (default: %(default)s)")
    k.add_argument("--port", type=_bounded(CLI_LIMITS["port"]), default=8080,
                   help=f"TCP port, {CLI_LIMITS['port'].describe()}; 0 picks any free port (default: %(default)s)")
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
    k.add_argument("--allow-host", type=_host, action="append", default=[], metavar="NAME",
                   help="also accept this name in the Host header (e.g. a TLS reverse proxy's); repeatable")
    k.add_argument("--allow-origin", type=_origin, action="append", default=[], metavar="URL",
                   help="also give control to pages of this origin, e.g. https://robot.lab; repeatable")
    k.set_defaults(func=_cmd_console)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ViewpointError as exc:
        _report(exc)
        return 2
    except KeyboardInterrupt:
        return 130


def _report(exc: ViewpointError) -> None:
    """Print a user error as one line on stderr, whatever characters its message holds."""
    print(one_line(f"viewpoint: error: {exc}"), file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
