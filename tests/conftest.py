"""Shared test set-up: makes ``tests/support.py`` importable as ``support`` (tests run in importlib mode), keeps
real time out of the unit tests, compiles numba's kernels once before xdist's workers start, orders the long tests
for xdist (``balance``) and measures each test's CPU time (``--cpu-durations``).

A test not marked ``wallclock`` (the marker is registered in pyproject.toml) fails if the thread running it calls
``time.sleep``: unit tests run on ``app.clock.ManualClock`` or wait on events, so a sleep there is either a hidden
dependence on timing or wasted suite time. Only end-to-end tests over real threads, sockets, ptys or browsers carry
the marker. Threads the code under test starts may sleep, and so may a library on the test's thread;
``support.wait_for`` polls with ``time.sleep``, so it counts as a sleep whenever its predicate is not already true.
"""

from __future__ import annotations

import itertools
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

sys.path.insert(0, str(Path(__file__).resolve().parent))

# Hypothesis's default 200 ms deadline per example is a timed test: on a loaded machine (or an example's first call,
# which may load a numba kernel) it fails examples that pass, as "Flaky". Speed lives in `viewpoint bench`.
hypothesis_settings.register_profile("viewpoint", deadline=None)
hypothesis_settings.load_profile("viewpoint")

_REAL_SLEEP = time.sleep
TESTS_DIR = str(Path(__file__).resolve().parent)
#: The repository: the working directory of the numba compiles, so ``python -c`` imports this checkout.
ROOT = Path(TESTS_DIR).parent

#: Fixtures that put a test on the wall clock end to end: a console served by viser with its runtime's threads
#: (``console``, the wire ``client`` on it, ``replay_console``) or a started session (``session``). A test using one
#: is marked ``wallclock`` at collection: it waits for threads and sockets, which only real time moves.
WALLCLOCK_FIXTURES = frozenset({"console", "client", "session", "replay_console"})


#: Every test in tests/browser (node ids start with this) drives a real Chromium against a served console: wall clock
#: by nature.
BROWSER_PREFIX = "tests/browser/"


#: The long tests, as nodeid prefixes with rough seconds (from ``pytest --durations``, on a loaded two-core machine:
#: only their order matters). The tests one prefix matches share a module fixture, so they stay together on one
#: worker. Every other module in tests/browser counts ``BROWSER_DEFAULT_S``; any other test is light.
LONG_TESTS: dict[str, float] = {
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[l_room_late_120]": 200.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[two_rooms_occluder]": 180.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[office_hide]": 155.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_late_60]": 105.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_hide_pv]": 95.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_distractor]": 85.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_hide_v]": 65.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_hide_p]": 45.0,
    "tests/app/test_scenarios.py::test_scenario_meets_the_criteria[paper_hide_vp]": 35.0,
    "tests/browser/test_console_browser.py": 250.0,
    "tests/browser/test_console_drag_browser.py": 110.0,
    "tests/app/test_vision_loop.py::test_paper_scene_": 110.0,
    "tests/test_packaging.py": 110.0,
    "tests/app/test_headless.py::test_scene_meets_the_criteria[office]": 100.0,
    "tests/app/test_headless.py::test_scene_meets_the_criteria[l_room]": 37.0,
    "tests/app/test_headless.py::test_scene_meets_the_criteria[two_rooms]": 25.0,
    "tests/app/test_sim_rflex.py": 55.0,
    "tests/app/test_bench.py": 50.0,
    "tests/app/test_warmup.py": 25.0,
    "tests/app/test_net_tracking.py::test_the_console_tracks_over_zenoh_and_survives_a_killed_camera_node": 40.0,
    "tests/app/test_net_tracking.py::test_headless_tracks_over_zenoh_and_survives_a_killed_camera_node": 50.0,
    "tests/app/test_net_nodes.py": 60.0,
    "tests/app/test_net_setup.py::test_the_console_serves_on_a_site_s_nodes": 15.0,
    "tests/app/test_net_views.py::test_the_console_shows_a_camera_node_s_view_and_survives_hostile_ones": 15.0,
}
BROWSER_DEFAULT_S = 60.0


def _in_browser_dir(item: pytest.Item) -> bool:
    # By node id (relative to the repository, pytest's rootdir): comparing paths cost seconds on thousands of items.
    return item.nodeid.startswith(BROWSER_PREFIX)


def _long_key(item: pytest.Item) -> str | None:
    """The LONG_TESTS prefix ``item`` belongs to (its browser module if unlisted), or None for a light test."""
    for prefix in LONG_TESTS:
        if item.nodeid.startswith(prefix):
            return prefix
    if _in_browser_dir(item):
        return item.nodeid.split("::", 1)[0]
    return None


def balance(items: list[pytest.Item], workers: int) -> list[pytest.Item]:
    """``items`` reordered for ``--dist worksteal`` on ``workers`` workers.

    worksteal hands each worker an equal contiguous share by count and lets an idle one steal the tail of a busy
    one's queue. Left in collection order the long tests bunch up in one share and finish last. Here the long blocks
    are dealt to the shares longest first, each to the share with the least long work so far (LPT), and lead their
    share; the light tests keep their order and fill the shares to equal counts, so the tails are light.
    """
    blocks: dict[str, list[pytest.Item]] = {}
    light: list[pytest.Item] = []
    for item in items:
        key = _long_key(item)
        (blocks.setdefault(key, []) if key is not None else light).append(item)
    shares: list[list[pytest.Item]] = [[] for _ in range(workers)]
    load = [0.0] * workers
    for key in sorted(blocks, key=lambda k: -LONG_TESTS.get(k, BROWSER_DEFAULT_S)):
        share = min(range(workers), key=load.__getitem__)
        shares[share].extend(blocks[key])
        load[share] += LONG_TESTS.get(key, BROWSER_DEFAULT_S)
    quota = [len(items) // workers + (1 if w < len(items) % workers else 0) for w in range(workers)]
    rest = iter(light)
    for w, share in enumerate(shares):
        share.extend(itertools.islice(rest, max(0, quota[w] - len(share))))
    shares[-1].extend(rest)
    return [item for share in shares for item in share]


def _cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0))


def pytest_sessionstart(session: pytest.Session) -> None:
    """In the xdist controller, before the workers start (xdist starts them in its own, later, sessionstart): fill
    numba's on-disk cache, one process per kernel module of ``app.warmup``, side by side.

    A fresh checkout (CI) has no cache; without this every worker compiles every kernel when its first test warms
    up (about 25 s of CPU each), and so does a subprocess test started before the cache is written. With a full
    cache the processes only load it (well under a second each). A failure here is left to the tests to report.
    """
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from app.warmup import KERNEL_MODULES

    compiles = [subprocess.Popen([sys.executable, "-c", f"import {name} as m; m.warmup()"], cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for name in KERNEL_MODULES]
    for process in compiles:
        process.wait()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _in_browser_dir(item) or WALLCLOCK_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.wallclock)
    # In an xdist worker (each collects, in the same order, and the controller deals by index).
    workers = int(getattr(config, "workerinput", {}).get("workercount", 1))
    if workers > 1:
        items[:] = balance(items, workers)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--cpu-durations", type=int, default=None, metavar="N",
        help="list the N tests that used the most CPU time (0: all), with the total and a quiet-machine estimate of "
             "the wall time: CPU time, unlike wall time, does not grow with the load of other processes")


def _cpu_s() -> float:
    """CPU seconds (user + system) used so far by this process, all its threads, and its children that have ended
    and been waited for (a test's subprocesses, a browser at its exit)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_CPU_AT_SETUP = pytest.StashKey[float]()
#: The user property a test's teardown report carries its CPU seconds in (set in the worker, read by the controller).
CPU_PROPERTY = "cpu_s"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item: pytest.Item):
    item.stash[_CPU_AT_SETUP] = _cpu_s()
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item: pytest.Item):
    yield
    # Set up, call and tear down, module fixtures included (they count for the first and the last test using them).
    # The teardown report, made after this, carries it to the xdist controller.
    item.user_properties.append((CPU_PROPERTY, _cpu_s() - item.stash[_CPU_AT_SETUP]))


@pytest.hookimpl(trylast=True)
def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    n = config.getoption("--cpu-durations")
    if n is None:
        return
    cpu: dict[str, float] = {}
    wall: dict[str, float] = {}
    for reports in terminalreporter.stats.values():
        for report in reports:
            if not isinstance(report, pytest.TestReport):
                continue
            wall[report.nodeid] = wall.get(report.nodeid, 0.0) + report.duration
            for key, value in report.user_properties:
                if key == CPU_PROPERTY:
                    cpu[report.nodeid] = value
    if not cpu:
        return
    total, cores = sum(cpu.values()), _cores()
    ranked = sorted(cpu, key=cpu.__getitem__, reverse=True)
    slowest = max(wall, key=wall.__getitem__)
    terminalreporter.write_sep("=", f"CPU time of {len(cpu)} tests: {total:.0f} s ({total / 60:.1f} min)")
    # On an otherwise idle machine the workers share the cores and the longest test (by CPU) ends last at worst.
    terminalreporter.write_line(f"quiet-machine estimate on {cores} cores: {total:.0f} s / {cores} + the costliest "
                                f"test's {cpu[ranked[0]]:.0f} s = {total / cores + cpu[ranked[0]]:.0f} s; the longest "
                                f"by wall time: {wall[slowest]:.0f} s ({slowest})")
    for nodeid in ranked[:n] if n > 0 else ranked:
        terminalreporter.write_line(f"{cpu[nodeid]:8.2f}s cpu {wall.get(nodeid, 0.0):8.2f}s wall  {nodeid}")


@pytest.fixture(autouse=True)
def _no_real_sleep(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch):
    """Fail an unmarked test whose own thread sleeps in real time (see the module doc)."""
    if request.node.get_closest_marker("wallclock") is not None:
        yield
        return
    test_thread = threading.current_thread()
    slept: list[float] = []

    def sleep(seconds: float) -> None:
        # Only the test's own code counts (a test module or tests/support.py), not a library's wait on the test's
        # thread (subprocess's wait with a timeout polls with sleep).
        caller = sys._getframe(1).f_code.co_filename
        if threading.current_thread() is test_thread and caller.startswith(TESTS_DIR):
            slept.append(seconds)
        _REAL_SLEEP(seconds)

    monkeypatch.setattr(time, "sleep", sleep)
    yield
    if slept:
        pytest.fail(f"slept {len(slept)} times ({sum(slept):.2f} s) of real time: run it on app.clock.ManualClock, "
                    "wait on an event, or mark it wallclock if it is an end-to-end timing test", pytrace=False)
