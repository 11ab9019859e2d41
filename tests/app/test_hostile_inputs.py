"""The hostile corpus: scene files and command-line values an attacker (or a slip) could give the CLI.

Every case runs through the real CLI (``app.cli.main`` in-process; the worst ones also as subprocesses under a
timeout, with their peak memory measured) and must exit with status 2, print exactly one line on stderr, no
traceback, and finish in bounded time and memory. Each case also names what its one line must say, so a case that
fails for another reason (a different check catching it by accident) fails the test.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from app.cli import main

#: Every hostile case must be refused within this (s), in-process; subprocesses also pay the interpreter's start.
CASE_SECONDS = 10.0
SUBPROCESS_SECONDS = 60.0
#: Peak resident memory (bytes) of a subprocess refusing a case: the interpreter, numpy and the TOML text.
SUBPROCESS_RSS = 400 * 1024 * 1024

BASE = """\
name = "hostile"
description = "a valid scene that every case below breaks in one place"
[grid]
resolution_m = 0.5
cells = [10, 8]
origin_m = [0.0, 0.0]
[[obstacles]]
name = "box"
rect_m = [2.0, 2.0, 3.0, 3.0]
[stationary_camera]
position_m = [0.75, 0.75]
yaw_rad = 0.0
height_m = 1.2
[robot]
start_m = [4.0, 1.0]
footprint_m = [0.63, 0.54]
inflation_m = 0.05
max_speed_mps = 0.6
max_turn_rate_radps = 1.2
max_accel_mps2 = 0.7
[subject]
waypoints_m = [[1.0, 3.5], [4.5, 3.5]]
speed_mps = 0.6
radius_m = 0.25
start_delay_s = 5.0
[planner]
ordering = "precision_subject_to_visibility"
c = 0.6
precision_goals = 8
clearance_m = 1.0
plan_rate_hz = 4.0
control_rate_hz = 10.0
[simulation]
bearing_noise_deg = 0.25
physics_rate_hz = 50.0
"""


def setting(key: str, value: str) -> str:
    """BASE with the line ``key = ...`` (a key that starts exactly one line) set to ``value``."""
    text, count = re.subn(rf"(?m)^{re.escape(key)} = .*$", lambda _: f"{key} = {value}", BASE)
    assert count == 1, key
    return text


def obstacles(count: int, shape: str = "rect_m = [2.0, 2.0, 3.0, 3.0]") -> str:
    return BASE + "".join(f'[[obstacles]]\nname = "o{i}"\n{shape}\n' for i in range(count))


def top_level(line: str) -> str:
    """BASE with ``line`` added among the top-level keys (anything appended to BASE lands in its last table)."""
    return BASE.replace('name = "hostile"\n', f'name = "hostile"\n{line}\n')


def grid(resolution: float, nx: int, ny: int) -> str:
    """BASE on another grid (the camera, robot and walk stay at their metres, inside any map of 5 x 4 m or more)."""
    return setting("resolution_m", repr(resolution)).replace("cells = [10, 8]", f"cells = [{nx}, {ny}]")


#: (case id, file text or bytes, what the one stderr line must contain).
FILES: list[tuple[str, str | bytes, str]] = [
    ("resolution nan", setting("resolution_m", "nan"), "grid.resolution_m: must be a finite number in"),
    ("resolution inf", setting("resolution_m", "inf"), "grid.resolution_m: must be a finite number in"),
    ("resolution -inf", setting("resolution_m", "-inf"), "got -inf"),
    ("resolution huge", setting("resolution_m", "1e308"), "grid.resolution_m: must be a finite number in"),
    ("resolution zero", setting("resolution_m", "0.0"), "grid.resolution_m: must be a finite number in"),
    ("resolution negative", setting("resolution_m", "-0.5"), "got -0.5"),
    ("resolution string", setting("resolution_m", '"0.5"'), "grid.resolution_m: expected a number, got str"),
    ("resolution bool", setting("resolution_m", "true"), "grid.resolution_m: expected a number, got bool"),
    ("resolution array", setting("resolution_m", "[0.5]"), "grid.resolution_m: expected a number, got list"),
    ("cells huge", BASE.replace("cells = [10, 8]", "cells = [100000, 100000]"), "grid.cells: each item must be"),
    ("cells product", BASE.replace("cells = [10, 8]", "cells = [10000, 10000]"), "the number of cells must be"),
    ("cells negative", BASE.replace("cells = [10, 8]", "cells = [-5, 10]"), "grid.cells: each item must be"),
    ("cells beyond int64", BASE.replace("cells = [10, 8]", f"cells = [{2**70}, 2]"), "grid.cells: each item"),
    ("cells float", BASE.replace("cells = [10, 8]", "cells = [10.5, 8]"), "expected a list of 2 integers"),
    ("cells string", BASE.replace("cells = [10, 8]", 'cells = "10x8"'), "expected a list of 2 integers"),
    ("extent huge", grid(10.0, 10000, 2), "the map's x extent (cells x resolution_m) must be"),
    ("origin huge", setting("origin_m", "[1e300, 0.0]"), "grid.origin_m: each item must be"),
    ("origin nan", setting("origin_m", "[nan, 0.0]"), "grid.origin_m: expected a list of 2 numbers"),
    ("inflation huge", setting("inflation_m", "1e6"), "robot.inflation_m: must be a finite number in"),
    ("inflation nan", setting("inflation_m", "nan"), "robot.inflation_m: must be"),
    ("inflation negative", setting("inflation_m", "-1.0"), "robot.inflation_m: must be"),
    ("inflation kernel", grid(0.005, 1000, 800).replace("inflation_m = 0.05", "inflation_m = 1.5"),
     "robot.inflation_m: the robot's configuration-space radius"),
    ("footprint huge", setting("footprint_m", "[1e9, 0.5]"), "robot.footprint_m: each item must be"),
    ("max speed inf", setting("max_speed_mps", "inf"), "robot.max_speed_mps: must be"),
    ("max speed zero", setting("max_speed_mps", "0.0"), "robot.max_speed_mps: must be"),
    ("turn rate huge", setting("max_turn_rate_radps", "1e30"), "robot.max_turn_rate_radps: must be"),
    ("accel negative", setting("max_accel_mps2", "-0.7"), "robot.max_accel_mps2: must be"),
    ("camera yaw nan", setting("yaw_rad", "nan"), "stationary_camera.yaw_rad: must be"),
    ("camera height huge", setting("height_m", "1e308"), "stationary_camera.height_m: must be"),
    ("camera position inf", setting("position_m", "[inf, 0.75]"), "stationary_camera.position_m: expected a list"),
    ("subject speed nan", setting("speed_mps", "nan"), "subject.speed_mps: must be"),
    ("subject delay huge", setting("start_delay_s", "1e12"), "subject.start_delay_s: must be"),
    ("subject radius negative", setting("radius_m", "-0.25"), "subject.radius_m: must be"),
    ("waypoint nan", setting("waypoints_m", "[[nan, 1.0]]"), "subject.waypoints_m[0]: expected a list of 2 numbers"),
    ("waypoints many", setting("waypoints_m", "[" + ", ".join(["[1.0, 3.5]"] * 5000) + "]"),
     "subject.waypoints_m: at most 1000 [x, y] pairs, got 5000"),
    ("walk long", grid(0.005, 10000, 400).replace("rect_m = [2.0, 2.0, 3.0, 3.0]", "rect_m = [2.0, 1.9, 2.1, 2.0]")
     .replace("waypoints_m = [[1.0, 3.5], [4.5, 3.5]]",
              "waypoints_m = [" + ", ".join(["[0.1, 0.1], [49.9, 1.9]"] * 500) + "]"),
     "subject.waypoints_m: the walk's length in cells (metres / resolution_m) must be a finite number in [0, 200000]"),
    ("c nan", setting("c", "nan"), "planner.c: must be a finite number in [0.05, 1.5] m/s, got nan"),
    ("c huge", setting("c", "1e9"), "planner.c: must be a finite number in [0.05, 1.5] m/s, got 1e+09"),
    ("c string", setting("c", '"fast"'), "planner.c: expected a number, got str"),
    ("c bool", setting("c", "true"), "planner.c: expected a number, got bool"),
    ("c beyond float", setting("c", "9" * 400), "planner.c: must be a finite number"),
    ("goals huge", setting("precision_goals", "1000000000"), "planner.precision_goals: must be an integer in"),
    ("goals float", setting("precision_goals", "2.5"), "planner.precision_goals: expected an integer"),
    ("plan rate zero", setting("plan_rate_hz", "0.0"), "planner.plan_rate_hz: must be"),
    ("control rate huge", setting("control_rate_hz", "1e12"), "planner.control_rate_hz: must be"),
    ("clearance inf", setting("clearance_m", "inf"), "planner.clearance_m: must be"),
    ("ordering unknown", setting("ordering", '"sideways"'), "planner.ordering: unknown ordering"),
    ("physics rate huge", setting("physics_rate_hz", "1e12"), "simulation.physics_rate_hz: must be"),
    ("noise nan", setting("bearing_noise_deg", "nan"), "simulation.bearing_noise_deg: must be"),
    ("noise huge", setting("bearing_noise_deg", "1e6"),
     "simulation.bearing_noise_deg: must be a finite number in [0, 45] deg"),
    ("unknown top key", top_level("colour = 3"), ": colour: unknown key (known: "),
    ("unknown table key", BASE + "gain = 3\n", "simulation.gain: unknown key"),
    ("key with a newline", top_level('"evil\\nkey" = 1'), ': evil\\x0akey: unknown key'),
    ("name with a newline", BASE.replace('name = "hostile"', 'name = "a\\nb"'), "name: must be one line of at most"),
    ("name a megabyte", BASE.replace('name = "hostile"', f'name = "{"n" * 1_000_000}"'), "name: must be one line"),
    ("description a megabyte", BASE.replace("a valid scene", "a" * 1_000_000), "description: must be one line of at"),
    ("grid not a table", BASE.replace("[grid]", "grid = 3\n[grid_]"), "grid: must be a table, got int 3"),
    ("obstacles not an array", top_level("obstacles = 3").replace(
        '[[obstacles]]\nname = "box"\nrect_m = [2.0, 2.0, 3.0, 3.0]\n', ""), "obstacles: expected an array of tables"),
    ("obstacle rect nan", BASE.replace("rect_m = [2.0, 2.0, 3.0, 3.0]", "rect_m = [nan, 2.0, 3.0, 3.0]"),
     "obstacles[0].rect_m: expected a list of 4 numbers"),
    ("obstacle circle inf", BASE.replace("rect_m = [2.0, 2.0, 3.0, 3.0]", "circle_m = [2.0, 2.0, inf]"),
     "obstacles[0].circle_m: expected a list of 3 numbers"),
    ("obstacles 20 000", obstacles(20_000), "obstacles: the number of obstacles must be an integer in [0, 5000]"),
    ("obstacle cells huge", BASE.replace("rect_m = [2.0, 2.0, 3.0, 3.0]", "cells = [" + "[1, 1], " * 200_000 + "]"),
     "obstacles[0].cells: at most 100000 [x, y] pairs"),
    ("camera far outside", setting("position_m", "[1e308, 0.75]"),
     "stationary_camera.position_m: [1e+308, 0.75] is outside"),
    ("rasterisation boxes", obstacles(4000, "rect_m = [0.0, 3.9, 5.0, 4.0]").replace(
        "cells = [10, 8]", "cells = [2000, 1600]").replace("resolution_m = 0.5", "resolution_m = 0.005"),
     "obstacles: the cells covered by the obstacles' bounding boxes (summed) must be"),
    ("cleared cells huge", BASE.replace("origin_m = [0.0, 0.0]", "origin_m = [0.0, 0.0]\ncleared_cells = ["
                                        + "[1, 1], " * 200_000 + "]"), "grid.cleared_cells: at most 100000"),
    ("nested arrays", "x = " + "[" * 5000 + "]" * 5000 + "\n", "not valid TOML: nested too deeply"),
    ("nested tables", "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n", "not valid TOML: nested too deeply"),
    ("invalid utf-8", BASE.encode() + b"# \xff\xfe\n", "not valid UTF-8 (byte"),
    ("byte-order mark", b"\xef\xbb\xbf" + BASE.encode(), "starts with a byte-order mark"),
    ("5 MB", BASE + "#" * (5 * 1024 * 1024) + "\n", "file is larger than the 4 MiB limit"),
    ("empty", "", "name: missing required field"),
    ("binary", bytes(range(256)) * 16, "not valid UTF-8"),
    ("not toml", "this is [not toml\n", "not valid TOML"),
    ("nul byte", BASE + "\x00\n", "not valid TOML"),
]


def run_cli(argv: list[str]) -> int:
    """``app.cli.main(argv)``'s exit status, argparse's SystemExit included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def assert_refused(argv: list[str], capsys: pytest.CaptureFixture[str], *expected: str) -> None:
    """The CLI exits 2 within CASE_SECONDS of CPU time with one stderr line containing each ``expected`` and no
    traceback. CPU time, not wall time: on two cores shared with the rest of the suite the wall time of the same work
    varied several-fold."""
    start = time.process_time()
    status = run_cli(argv)
    elapsed = time.process_time() - start
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert status == 2, (out, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and all(e in lines[0] for e in expected), lines[0]
    assert elapsed < CASE_SECONDS


def write(tmp_path: Path, content: str | bytes) -> Path:
    path = tmp_path / "hostile.toml"
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


def test_the_base_scene_is_valid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """So each case below fails because of its one change."""
    assert run_cli(["check-scene", str(write(tmp_path, BASE))]) == 0
    assert "ok: hostile" in capsys.readouterr().out


@pytest.mark.parametrize("case, content, expected", FILES, ids=[f[0] for f in FILES])
def test_hostile_scene_file(
    case: str, content: str | bytes, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, content)
    assert_refused(["check-scene", str(path)], capsys, f"viewpoint: error: {path}: ", expected)


def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "scene.fifo"
    os.mkfifo(path)
    return path


def symlink_loop(tmp_path: Path) -> Path:
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.symlink_to(b)
    b.symlink_to(a)
    return a


def link_to_dev_zero(tmp_path: Path) -> Path:
    path = tmp_path / "zero.toml"
    path.symlink_to("/dev/zero")
    return path


#: (case id, a function of tmp_path making the path, what the line must say).
PATHS: list[tuple[str, Callable[[Path], Path], str]] = [
    ("fifo", fifo, "cannot read file: a FIFO, expected a regular file"),
    ("dev zero", lambda _: Path("/dev/zero"), "cannot read file: a device, expected a regular file"),
    ("link to dev zero", link_to_dev_zero, "cannot read file: a device, expected a regular file"),
    ("directory", lambda tmp: tmp, "cannot read file: a directory, expected a regular file"),
    ("symlink loop", symlink_loop, "cannot read file: Too many levels of symbolic links"),
    ("missing", lambda tmp: tmp / "absent.toml", "file not found"),
    ("under a file", lambda tmp: write(tmp, BASE) / "x.toml", "cannot read file: Not a directory"),
]


@pytest.mark.parametrize("case, make, expected", PATHS, ids=[p[0] for p in PATHS])
def test_hostile_scene_path(
    case: str, make: Callable[[Path], Path], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert_refused(["check-scene", str(make(tmp_path))], capsys, expected)


#: (case id, argv, what the line must say).
FLAGS: list[tuple[str, list[str], str]] = [
    ("duration inf", ["headless", "--duration", "inf"], "argument --duration: must be a finite number in"),
    ("duration nan", ["headless", "--duration", "nan"], "argument --duration: must be a finite number in"),
    ("duration negative", ["headless", "--duration", "-3"], "got -3"),
    ("duration zero", ["headless", "--duration", "0"], "argument --duration: must be"),
    ("duration huge", ["headless", "--duration", "1e9"], "argument --duration: must be"),
    ("duration overflow", ["headless", "--duration", "1e400"], "got inf"),
    ("duration text", ["headless", "--duration", "long"], "argument --duration: expected a number, got 'long'"),
    ("seed negative", ["headless", "--seed", "-1"], "argument --seed: must be an integer in [0, 4294967295], got -1"),
    ("seed 2**32", ["headless", "--seed", str(2**32)], "argument --seed: must be an integer in [0, 4294967295]"),
    ("seed float", ["headless", "--seed", "1.5"], "argument --seed: expected an integer, got '1.5'"),
    ("seed 5000 digits", ["headless", "--seed", "9" * 5000], "argument --seed: expected an integer"),
    ("ordering unknown", ["headless", "--ordering", "sideways"], "argument --ordering: unknown ordering"),
    ("observations unknown", ["headless", "--observations", "psychic"], "argument --observations: invalid choice"),
    ("port negative", ["console", "--port", "-1"], "argument --port: must be an integer in [0, 65535], got -1"),
    ("port 65536", ["console", "--port", "65536"], "argument --port: must be an integer in [0, 65535]"),
    ("port 99999", ["console", "--port", "99999"], "argument --port: must be an integer in [0, 65535]"),
    ("port text", ["console", "--port", "http"], "argument --port: expected an integer, got 'http'"),
    ("host empty", ["console", "--host", ""], "argument --host: expected an IP address or a host name"),
    ("host too long", ["console", "--host", "a" * 300], "argument --host: expected an IP address or a host name"),
    ("host with a space", ["console", "--host", "bad host"], "argument --host: expected an IP address"),
    ("host bad address", ["console", "--host", "999.1.1.1"], "argument --host: expected an IP address"),
    ("host a URL", ["console", "--host", "http://evil.example/"], "argument --host: expected an IP address"),
    ("host a newline", ["console", "--host", "a\nb"], "argument --host: expected an IP address"),
    ("allow-host a space", ["console", "--allow-host", "a b"], "argument --allow-host: expected an IP address"),
    ("allow-origin script", ["console", "--allow-origin", "javascript:alert(1)"],
     "argument --allow-origin: expected an"),
    ("allow-origin path", ["console", "--allow-origin", "http://x.example/p"], "argument --allow-origin: expected an"),
    ("allow-origin port", ["console", "--allow-origin", "http://x.example:99999"], "argument --allow-origin: expected"),
    ("timeout nan", ["check-rig", "rig.toml", "--timeout", "nan"], "argument --timeout: must be a finite number"),
    ("timeout inf", ["check-rig", "rig.toml", "--timeout", "inf"], "argument --timeout: must be a finite number"),
    ("timeout negative", ["check-rig", "rig.toml", "--timeout", "-1"], "argument --timeout: must be"),
    ("no command", [], "the following arguments are required: COMMAND"),
]


@pytest.mark.parametrize("case, argv, expected", FLAGS, ids=[f[0] for f in FLAGS])
def test_hostile_flag(case: str, argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(argv, capsys, expected)


def test_valid_hosts_and_ports_parse() -> None:
    from app.cli import build_parser

    for host in ("127.0.0.1", "::1", "0.0.0.0", "localhost", "robot-lab.example.org", "lab7."):
        args = build_parser().parse_args(["console", "--host", host, "--port", "0"])
        assert args.port == 0 and args.host == host


def test_check_scene_reports_every_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write(tmp_path, BASE)
    bad = tmp_path / "bad.toml"
    bad.write_text(setting("c", "nan"))
    status = run_cli(["check-scene", str(bad), str(good), "/dev/zero", str(good)])
    out, err = capsys.readouterr()
    assert status == 2
    ok = f"{good}: ok: hostile, 10x8 cells of 0.5 m, 1 obstacles, 2 waypoints, ordering precision_subject_to_visibility"
    assert out.splitlines() == [ok, ok]
    assert [line.split(": ")[2] for line in err.splitlines()] == [str(bad), "/dev/zero"]


#: The CLI in a fresh interpreter that, on its way out, writes its own peak resident memory (VmHWM, KiB) to the file
#: named by argv[1]. VmHWM belongs to the exec'd program's memory: the wait4 usage of a forked child also counts the
#: copy of the parent it was before exec, so it read 445 MB for a 26 MB child of a worker that had run the scenarios.
_MEASURED_CLI = """
import atexit, runpy, sys
hwm_path = sys.argv.pop(1)

def _write_hwm():
    with open("/proc/self/status") as status, open(hwm_path, "w") as out:
        out.write(next(line.split()[1] for line in status if line.startswith("VmHWM:")))

atexit.register(_write_hwm)
sys.argv[0] = "viewpoint"
runpy.run_module("app.cli", run_name="__main__", alter_sys=True)
"""


def run_subprocess(argv: list[str], tmp_path: Path) -> tuple[int, str, int]:
    """Run the CLI in a fresh interpreter: (exit status, stderr, its peak resident memory in bytes).

    stderr goes to a file, so a child that writes without end cannot block on a full pipe; one that runs past
    SUBPROCESS_SECONDS is killed and fails the test.
    """
    err_path = tmp_path / "stderr.txt"
    hwm_path = tmp_path / "vmhwm.txt"
    with err_path.open("w") as err_file:
        proc = subprocess.Popen([sys.executable, "-c", _MEASURED_CLI, str(hwm_path), *argv],
                                stdout=subprocess.DEVNULL, stderr=err_file)
    # A timer kills a child that runs too long; the test blocks in wait until the child ends either way, instead of
    # polling.
    overdue = threading.Event()

    def kill() -> None:
        overdue.set()
        proc.kill()

    timer = threading.Timer(SUBPROCESS_SECONDS, kill)
    timer.start()
    try:
        proc.wait()
    finally:
        timer.cancel()
    if overdue.is_set():
        pytest.fail(f"viewpoint {' '.join(argv)[:80]} did not finish within {SUBPROCESS_SECONDS} s")
    assert hwm_path.exists(), f"the child wrote no peak memory (exit {proc.returncode}): {err_path.read_text()[-500:]}"
    return proc.returncode, err_path.read_text(), int(hwm_path.read_text()) * 1024


SUBPROCESS_CASES = ["nested arrays", "inflation huge", "obstacles 20 000", "5 MB", "physics rate huge"]


@pytest.mark.parametrize("case", SUBPROCESS_CASES)
def test_worst_files_in_a_subprocess(case: str, tmp_path: Path) -> None:
    content, expected = next((c, e) for name, c, e in FILES if name == case)
    path = write(tmp_path, content)
    status, err, rss = run_subprocess(["headless", "--scene", str(path), "--no-progress"], tmp_path)
    assert status == 2 and len(err.splitlines()) == 1 and expected in err and "Traceback" not in err, err
    assert rss < SUBPROCESS_RSS


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["check-scene", "FIFO"], "a FIFO, expected a regular file"),
        (["check-scene", "/dev/zero"], "a device, expected a regular file"),
        (["headless", "--duration", "inf"], "argument --duration: must be a finite number"),
        (["headless", "--seed", "-1"], "argument --seed: must be an integer"),
    ],
)
def test_worst_paths_and_flags_in_a_subprocess(argv: list[str], expected: str, tmp_path: Path) -> None:
    argv = [str(fifo(tmp_path)) if a == "FIFO" else a for a in argv]
    status, err, rss = run_subprocess(argv, tmp_path)
    assert status == 2 and len(err.splitlines()) == 1 and expected in err and "Traceback" not in err, err
    assert rss < SUBPROCESS_RSS


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"duration": math.inf}, "duration: must be a finite number in [0.001, 3600] s, got inf"),
        ({"duration": -1.0}, "duration: must be a finite number in"),
        ({"seed": -1}, "seed: must be an integer in [0, 4294967295], got -1"),
        ({"seed": 2**40}, "seed: must be an integer in [0, 4294967295]"),
        ({"observations": "psychic"}, "observations: unknown observations 'psychic'"),
    ],
)
def test_run_headless_checks_its_arguments_before_building_anything(kwargs: dict[str, object], expected: str) -> None:
    from app.headless import run_headless
    from core.errors import ViewpointError
    from core.scene import load_scene

    with pytest.raises(ViewpointError) as info:
        run_headless(load_scene("paper_room"), **kwargs)  # type: ignore[arg-type]
    assert str(info.value).startswith(expected)
