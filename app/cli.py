"""The ``viewpoint`` command line: console, headless, team, bench, check-scene, check-rig.

User errors (``ViewpointError``) and bad flags print one line on stderr and exit with status 2, without a traceback.
Every numeric flag is checked against its entry in ``core.limits.CLI_LIMITS`` as it is parsed.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import NoReturn
from urllib.parse import urlsplit

from app.log import configure as configure_logging
from app.observations import Observations
from app.robots import ROBOT_KINDS
from core.errors import ViewpointError
from core.limits import CLI_LIMITS, REPLAY_LIMITS, Limit
from core.scene import DEFAULT_SCENE, Ordering, Scene, load_scene
from core.toml_fields import one_line

#: The distribution whose version ``--version`` prints (pyproject's ``[project] name``).
DISTRIBUTION = "viewpoint-control"

log = logging.getLogger("viewpoint")


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (argparse's usage block wraps over several): the message and
    where to find the usage. The exit status stays argparse's 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, one_line(f"{self.prog}: error: {message} (see {self.prog} --help)") + "\n")


#: The short forms of the orderings (quote them in a shell: ``--ordering 'p<|v'``, or bash reads a pipe).
_ORDERING_SHORT = {
    "p<|v": Ordering.PRECISION_SUBJECT_TO_VISIBILITY,
    "v<|p": Ordering.VISIBILITY_SUBJECT_TO_PRECISION,
    "v": Ordering.VISIBILITY_ONLY,
    "p": Ordering.PRECISION_ONLY,
}


def _ordering_choices() -> str:
    """Every ordering with its short form, for help and errors: ``precision_subject_to_visibility ('p<|v'), ...``."""
    short = {ordering: text for text, ordering in _ORDERING_SHORT.items()}
    return ", ".join(f"{o.value} ('{short[o]}')" for o in Ordering)


def _ordering(text: str) -> Ordering:
    """An argparse type: an ordering by its name or its short form."""
    if text in _ORDERING_SHORT:
        return _ORDERING_SHORT[text]
    try:
        return Ordering(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"unknown ordering {_quoted(text)} (one of: {_ordering_choices()})") from None




def _observations(text: str) -> Observations:
    """An argparse type: an ``--observations`` name ("ideal", the old name of "simulated", still accepted)."""
    try:
        return Observations.parse(text)
    except ViewpointError:
        # argparse's own wording for a bad choice (the old name is accepted but not offered)
        choices = ", ".join(repr(o.value) for o in Observations)
        raise argparse.ArgumentTypeError(f"invalid choice: {_quoted(text)} (choose from {choices})") from None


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
    from app.recording.run import RecordSpec, run_directory

    scene = load_scene(args.scene)
    if args.zenoh:
        return _headless_zenoh(args, scene)
    record = RecordSpec.from_args(args)
    if record.enabled:  # the directory is made here so that it can be named before the run starts
        record = replace(record, path=run_directory(record, scene.name))
        print(f"viewpoint: recording to {record.path}", file=sys.stderr, flush=True)
    summary = run_headless(
        scene,
        duration=args.duration,
        seed=args.seed,
        ordering=args.ordering,
        progress=not args.no_progress,
        observations=args.observations,
        robot=args.robot,
        start_tracking_at=args.start_tracking_at,
        record=record,
    )
    if args.json:
        print(json.dumps(summary))
    else:
        width = max(len(k) for k in summary)
        for key, value in summary.items():
            print(f"{key:<{width}}  {value}")
    return 0


def _headless_zenoh(args: argparse.Namespace, scene: Scene) -> int:
    """``viewpoint headless --zenoh``: the wall-clock runtime on the site's nodes (``app.net.headless``)."""
    from app.net.headless import run_remote
    from app.net.nodes import zenoh_options
    from app.setup import SetupOptions

    print("viewpoint: --zenoh: on the wall clock, not recorded", file=sys.stderr, flush=True)
    options = SetupOptions.parse(net=zenoh_options(args), net_wait_s=args.zenoh_wait)
    summary = run_remote(scene, args.duration, options)
    print(json.dumps(summary) if args.json else "\n".join(f"{k:<28}  {v}" for k, v in summary.items()))
    return 0


def _cmd_team(args: argparse.Namespace) -> int:
    from app.team_headless import run_team, run_team_against_alone, with_robots

    scene = load_scene(args.scene)
    if args.robots is not None:
        scene = with_robots(scene, [name.strip() for name in args.robots.split(",")])
    run = run_team_against_alone if args.against_alone else run_team
    summary = run(scene, duration=args.duration, seed=args.seed)
    print(json.dumps(summary) if args.json else "\n".join(f"{key:<28}  {value}" for key, value in summary.items()))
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
        # Several observers are named; a scene of one camera and one robot keeps the line it always had.
        several = len(scene.cameras) > 1 or len(scene.robots) > 1
        observers = f", {len(scene.cameras)} stationary cameras, {len(scene.robots)} robots" if several else ""
        print(
            f"{path}: ok: {scene.name}, {g.nx}x{g.ny} cells of {g.resolution:g} m, {len(scene.obstacles)} obstacles, "
            f"{len(scene.subject.waypoints)} waypoints{observers}, ordering {scene.planner.ordering.value}"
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


def _cmd_report(args: argparse.Namespace) -> int:
    from app.report import report_paths

    report_paths([Path(p) for p in args.paths], Path(args.out) if args.out else None, sys.stdout, args.json)
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from app.console.replay import serve_replay

    return serve_replay(args)


def _cmd_console(args: argparse.Namespace) -> int:
    from app.console import serve

    return serve(args)


_EXAMPLES = """examples:
  viewpoint check-scene paper_room office          validate shipped scenes (or paths to scene files)
  viewpoint headless --scene office --json         120 s of the office on a simulated clock, as JSON
  viewpoint headless --ordering 'v<|p'             quote the short orderings: bash reads | as a pipe
  viewpoint console --port 8080                    the operator console at http://127.0.0.1:8080
  viewpoint COMMAND --help                         what each command does and takes"""


def _subcommand(sub: argparse._SubParsersAction[_Parser], name: str, summary: str, description: str) -> _Parser:
    """A subcommand with its one-line ``summary`` (in ``viewpoint --help``) and a longer ``description`` (in its own
    ``--help``), laid out as written."""
    parser: _Parser = sub.add_parser(name, help=summary, description=f"{summary}.\n\n{description}",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    return parser


def _add_observations(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--observations", type=_observations, default="vision", metavar="{vision,simulated}",
        help="where bearings come from: 'vision' renders both cameras' images and finds the person in them; "
             "'simulated' takes the true bearings plus Gaussian noise (the scene's [simulation] bearing_noise_deg; "
             "'ideal' is a deprecated alias) (default: %(default)s)",
    )


def _add_record(parser: argparse.ArgumentParser) -> None:
    """The recording flags (``app.recording``), the same for headless and the console."""
    parser.add_argument("--no-record", action="store_true",
                        help="record nothing (by default every run records to runs/<UTC time>-<scene>/)")
    parser.add_argument("--record", type=Path, default=None, metavar="PATH",
                        help="record to the run directory PATH instead (created; must not hold a recording)")
    for key, default, what in (("record_max_mb", 1024.0, "stop recording once run.mcap would pass this size"),
                               ("record_camera_hz", 1.0, "camera views recorded per second, 0 for none"),
                               ("record_grid_hz", 1.0, "plan grids (potentials, kappa) recorded per second")):
        parser.add_argument(f"--{key.replace('_', '-')}", type=_bounded(CLI_LIMITS[key]), default=default,
                            metavar="N", help=f"{what}, {CLI_LIMITS[key].describe()} (default: %(default)s)")


def _add_robot(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--robot", choices=ROBOT_KINDS, default="sim",
        help="'sim' commands the simulated base directly; 'sim-rflex' drives it through the rFLEX protocol on a "
             "pseudo-terminal, paced to real time (default: %(default)s)",
    )


def build_parser() -> argparse.ArgumentParser:
    from app.bench import available

    parser = _Parser(prog="viewpoint", description="Viewpoint control: planning, console, simulation.",
                     epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log more on stderr: -v adds info, -vv debug (default: warnings and errors)")
    parser.add_argument("-q", "--quiet", action="count", default=0,
                        help="log less: -q errors only, -qq nothing but critical failures")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    h = _subcommand(sub, "headless", "run a scene on a simulated clock and print a summary",
                    "The same stages as the console, in one loop on a simulated clock: deterministic for a seed\n"
                    "(with --robot sim) and faster than real time. The summary (time visible, mean kappa, bumps...)\n"
                    "goes to stdout, as a table or with --json as one JSON object; progress goes to stderr.")
    h.add_argument("--scene", default=DEFAULT_SCENE,
                   help="scene name in static_scenes/ or a path to a scene file (default: %(default)s)")
    h.add_argument("--duration", type=_bounded(CLI_LIMITS["duration"]), default=120.0,
                   help=f"simulated seconds, {CLI_LIMITS['duration'].describe()} (default: %(default)s)")
    h.add_argument("--seed", type=_bounded(CLI_LIMITS["seed"]), default=0,
                   help=f"random seed, {CLI_LIMITS['seed'].describe()} (default: %(default)s)")
    h.add_argument("--ordering", type=_ordering, default=None, metavar="ORDERING",
                   help=f"override the scene's subject-to ordering, one of: {_ordering_choices()}")
    _add_observations(h)
    _add_robot(h)
    h.add_argument("--start-tracking-at", type=_bounded(CLI_LIMITS["duration"]), default=0.0, metavar="S",
                   help="start with tracking off and turn it on at S simulated seconds (default: tracking from 0)")
    _add_record(h)
    _add_zenoh(h)
    h.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    h.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    h.set_defaults(func=_cmd_headless)

    t = _subcommand(sub, "team", "run every robot and camera of a scene on a simulated clock",
                    "Every stationary camera and every robot of the scene ([[stationary_cameras]], [[robots]]):\n"
                    "the fix of all bearings, one plan per robot per cycle (core.team), simulated bearings. The\n"
                    "summary (collisions, visible fraction, the team's kappa_n against the best single pair) goes to\n"
                    "stdout. Deterministic for a seed.")
    t.add_argument("--scene", default="two_teams",
                   help="scene name in static_scenes/ or a path to a scene file (default: %(default)s)")
    t.add_argument("--duration", type=_bounded(CLI_LIMITS["duration"]), default=60.0,
                   help=f"simulated seconds, {CLI_LIMITS['duration'].describe()} (default: %(default)s)")
    t.add_argument("--seed", type=_bounded(CLI_LIMITS["seed"]), default=0,
                   help=f"random seed, {CLI_LIMITS['seed'].describe()} (default: %(default)s)")
    t.add_argument("--robots", default=None, metavar="NAME,...", help="only these robots (default: all)")
    t.add_argument("--against-alone", action="store_true",
                   help="also run each robot alone (every camera kept) and report its final kappa_n")
    t.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    t.set_defaults(func=_cmd_team)

    c = _subcommand(sub, "check-scene", "validate scene files",
                    "Reads every file given (a path, or a scene name in static_scenes/) and reports each: one\n"
                    "'PATH: ok: ...' line on stdout, or one 'viewpoint: error: PATH: FIELD: ...' line on stderr.\n"
                    "Exits with 2 if any file failed.")
    c.add_argument("paths", nargs="+", metavar="PATH", help="scene files or scene names, e.g. paper_room")
    c.set_defaults(func=_cmd_check_scene)

    r = _subcommand(sub, "check-rig", "validate a rig file and probe its serial port and cameras",
                    "Loads the rig (its robot constants, cameras and scene), then opens the rFLEX port and waits for\n"
                    "a status report and odometry, and grabs one frame from each camera. One 'OK' or 'FAIL' line per\n"
                    "check; the robot is never moved (the brake stays as it is). Exits with 2 if any check failed.")
    r.add_argument("path", metavar="PATH", help="the rig file (TOML), e.g. static_scenes/rigs/atrv_mini.rig.toml")
    r.add_argument("--timeout", type=_bounded(CLI_LIMITS["timeout"]), default=3.0, metavar="S",
                   help="seconds to wait for the base's status and for each camera's first frame, "
                        f"{CLI_LIMITS['timeout'].describe()} (default: %(default)s)")
    r.set_defaults(func=_cmd_check_rig)

    names = available()
    b = _subcommand(sub, "bench", "run the benchmarks and print their figures",
                    f"Benchmarks: {', '.join(names)}.\n"
                    "A table of figures goes to stderr as they arrive; --json prints them as one list on stdout.")
    b.add_argument("only", nargs="*", metavar="NAME", help=f"benchmarks to run, of: {', '.join(names)} (default: all)")
    b.add_argument("--quick", action="store_true", help="small sizes only (seconds, for smoke tests)")
    b.add_argument("--json", action="store_true", help="print the results as one JSON list on stdout")
    b.set_defaults(func=_cmd_bench)

    k = _subcommand(sub, "console", "serve the browser operator console",
                    "Serves the operator console (viser) on HOST:PORT: the map and its edits, the plan, the robot,\n"
                    "the camera views, settings and the E-STOP. In simulation by default; with --rig, on the real\n"
                    "robot and cameras the rig file names.")
    k.add_argument("--scene", default=DEFAULT_SCENE, help="scene name or path (default: %(default)s)")
    _add_address(k)
    _add_robot(k)
    k.add_argument("--rig", default=None, help="a rig file (TOML): run on the real robot and cameras it names")
    _add_observations(k)
    _add_record(k)
    _add_allowed(k, "give control to")
    _add_zenoh(k)
    k.set_defaults(func=_cmd_console)
    _add_replay_and_report(sub)
    n = _subcommand(sub, "node", "run a camera or robot node on this host, over Zenoh",
                    "A node serves one camera or one robot to the consoles and headless runs of its site\n"
                    "('--zenoh'), over Zenoh peer sessions on the endpoints given (no multicast scouting). Every\n"
                    "message is sealed with the site's key (--key-file or $VIEWPOINT_SITE_KEY). Runs until Ctrl-C.")
    from app.net.nodes import add_node_parser

    add_node_parser(n, _bounded, CLI_LIMITS)
    return parser


def _add_zenoh(parser: argparse.ArgumentParser) -> None:
    from app.net.nodes import add_zenoh_flags

    add_zenoh_flags(parser, _bounded, CLI_LIMITS)


def _add_address(parser: argparse.ArgumentParser) -> None:
    """Where a console (live or replay) serves: ``--host`` and ``--port``."""
    parser.add_argument("--host", type=_host, default="127.0.0.1",
                        help="interface to bind: an IP address or a host name (default: %(default)s)")
    parser.add_argument("--port", type=_bounded(CLI_LIMITS["port"]), default=8080,
                        help=f"TCP port, {CLI_LIMITS['port'].describe()}; 0 picks any free port (default: %(default)s)")


def _add_allowed(parser: argparse.ArgumentParser, what: str) -> None:
    """The gate's extra names: ``--allow-host`` and ``--allow-origin`` (whose pages it will ``what``)."""
    parser.add_argument("--allow-host", type=_host, action="append", default=[], metavar="NAME",
                        help="also accept this name in the Host header (e.g. a TLS reverse proxy's); repeatable")
    parser.add_argument("--allow-origin", type=_origin, action="append", default=[], metavar="URL",
                        help=f"also {what} pages of this origin, e.g. https://robot.lab; repeatable")


def _add_replay_and_report(sub: argparse._SubParsersAction[_Parser]) -> None:
    from app.console.replay import SPEEDS

    p = _subcommand(sub, "replay", "open the console on a recorded run",
                    "Serves the console's view of a recording (a run directory or its run.mcap): every layer, plot\n"
                    "and camera view as it was, with Play, Pause, a timeline and the speed. Nothing in it acts on a\n"
                    "robot: there is no E-STOP, no tracking, drive, map or settings control.")
    p.add_argument("path", metavar="FILE", help="a run directory (runs/<UTC>-<scene>/) or its run.mcap")
    _add_address(p)
    _add_allowed(p, "serve")
    p.add_argument("--speed", type=_bounded(REPLAY_LIMITS["speed"]), default=1.0,
                   help=f"playback speed, {REPLAY_LIMITS['speed'].describe()}; the console offers "
                        f"{', '.join(f'{s:g}' for s in SPEEDS)} (default: %(default)s)")
    p.add_argument("--play", action="store_true", help="start playing at once (default: paused at the start)")
    p.set_defaults(func=_cmd_replay)

    r = _subcommand(sub, "report", "print a recorded run's metrics and write its plots",
                    "For each run (a run directory, its run.mcap, or a folder of run directories): the metrics on\n"
                    "stdout (one 'key  value' line each, values as JSON) and PNG plots: trajectory.png (the path\n"
                    "over the final kappa field), timeline.png (kappa, V, speed, target state) and, in simulation,\n"
                    "errors.png (heading and triangulation error). Plots go to RUN/report/ unless --out is given.")
    r.add_argument("paths", nargs="+", metavar="FILE|DIR", help="run directories, run.mcap files or folders of runs")
    r.add_argument("--out", default=None, metavar="DIR",
                   help="write the plots here (a folder per run when there are several) instead of RUN/report/")
    r.add_argument("--json", action="store_true", help="one JSON object per run on stdout instead of the table")
    r.set_defaults(func=_cmd_report)


def _version() -> str:
    """The installed distribution's version, or "unknown" when run from a checkout that was never installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose - args.quiet)
    try:
        return int(args.func(args))
    except ViewpointError as exc:
        _report(exc)
        return 2
    except KeyboardInterrupt:
        return 130


def _report(exc: ViewpointError) -> None:
    """Log a user error: one line ``viewpoint: error: ...`` on stderr, whatever characters its message holds."""
    log.error("%s", exc)


if __name__ == "__main__":
    sys.exit(main())
