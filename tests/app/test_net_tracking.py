"""The must-show runs: a pipeline and three node processes on loopback (two cameras, one robot) track in simulation;
a camera node killed is shown lost within 1 s, and tracking recovers when it is restarted. Once with the console
(served on a free port with the set-up ``viewpoint console --zenoh`` builds, tracking started with its Start
control by a wire client), once with ``headless --zenoh``'s runtime."""

from __future__ import annotations

import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from support import wait_for
from zenoh_support import KEY, endpoint, free_port, node, options, stop

from app.benchmarks.console import WireClient
from app.net.envelope import KEY_ENV
from app.net.headless import run_remote
from app.pipeline import Snapshot
from app.recording.run import RecordSpec
from app.setup import Setup, SetupOptions
from core.health import Level
from core.messages import TargetState
from core.scene import load_scene

pytest.importorskip("zenoh")
pytestmark = pytest.mark.wallclock

KILL_AT_S, RESTART_AT_S, DURATION_S = 14.0, 20.0, 32.0
#: How often the runs are sampled (s).
SAMPLE_S = 0.1


@dataclass
class Site:
    """The three node processes of a run; :meth:`act` kills the stationary camera node at :data:`KILL_AT_S` (SIGKILL:
    no goodbye) and starts it again at :data:`RESTART_AT_S` on the same port."""

    port: int = field(default_factory=free_port)
    processes: list[subprocess.Popen[str]] = field(default_factory=list)
    events: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # The person stands at the walk's start (in sight of both cameras) for the whole test: what is tested is the
        # network (a lost node, its return), not the robot's race against the walk on a loaded machine.
        self.epoch = ("--sim-epoch", f"{time.time() + 120.0:.3f}")
        robot_port = free_port()
        self.stationary_port = free_port()
        self.processes += [node("robot", "robot", robot_port, (self.port,), *self.epoch),
                           node("camera", "robot", free_port(), (self.port, robot_port), *self.epoch),
                           self._stationary()]

    def _stationary(self) -> subprocess.Popen[str]:
        return node("camera", "stationary", self.stationary_port, (self.port,), *self.epoch)

    def act(self, elapsed: float) -> None:
        if elapsed >= KILL_AT_S and "killed" not in self.events:
            self.processes[2].kill()
            self.events["killed"] = elapsed
        if elapsed >= RESTART_AT_S and "restarted" not in self.events:
            self.processes.append(self._stationary())
            self.events["restarted"] = elapsed

    def stop(self) -> list[str]:
        """Stop every node; their stderr."""
        return [stop(p) for p in self.processes]


def tracked(snapshot: Snapshot) -> bool:
    return snapshot.estimate is not None and snapshot.estimate.state is TargetState.OK


def check_run(samples: list[tuple[float, Snapshot]], events: dict[str, float]) -> float:
    """The assertions both runs share, on (elapsed s, snapshot) samples; the elapsed time the gauge went RED."""
    before = [s for e, s in samples if KILL_AT_S - 5.0 <= e < events["killed"]]
    assert sum(map(tracked, before)) >= 0.8 * len(before)
    assert all(s.health.stationary_camera.level is Level.OK for s in before)
    # Lost within 1 s of the kill (the gauge is RED, the fix is gone), and it stays so while the node is down.
    red_at = next(e for e, s in samples if e > events["killed"] and s.health.stationary_camera.level is Level.RED)
    assert red_at - events["killed"] <= 1.0 + SAMPLE_S, (red_at, events)
    down = [s for e, s in samples if red_at <= e < events["restarted"]]
    assert all(s.health.stationary_camera.level is Level.RED for s in down)
    assert not any(map(tracked, down[-10:]))
    # Recovered: the camera's gauge is OK again and the track is OK for most of the last seconds.
    after = [s for e, s in samples if e >= DURATION_S - 5.0]
    assert all(s.health.stationary_camera.level is Level.OK for s in after)
    assert sum(map(tracked, after)) >= 0.8 * len(after)
    assert all(s.robot_status.link_ok for _, s in samples[-20:])
    return red_at


def test_the_console_tracks_over_zenoh_and_survives_a_killed_camera_node(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    from app.cli import build_parser
    from app.console import Console
    from app.console.app import setup_factory

    site = Site()
    monkeypatch.setenv(KEY_ENV, KEY.secret.decode())
    args = build_parser().parse_args(["console", "--port", "0", "--no-record", "--zenoh", "--zenoh-wait", "30",
                                      "--loopback-only", "--listen", endpoint(site.port)])
    samples: list[tuple[float, Snapshot]] = []
    shown: list[tuple[float, str, str]] = []  # (elapsed s, status block, observers table) as the tabs get them
    console: Console | None = None
    wc: WireClient | None = None
    try:
        scene, make_setup = setup_factory(args)
        console = Console(scene, make_setup, port=0, save_dir=tmp_path,
                          record=RecordSpec(enabled=False, root=tmp_path / "runs"))
        console.start()
        wc = WireClient(console.port)
        assert wc.connected.wait(30.0) and not wc.error and wait_for(lambda: len(console.panels) == 1, 30.0)
        panel = next(iter(console.panels.values()))
        wc.send({"type": "GuiUpdateMessage", "uuid": next(h for h in panel.gated if h.label == "Start tracking")
                 ._impl.uuid, "updates": {"value": True}})
        assert wait_for(lambda: console.session.snapshot is not None and console.session.snapshot.tracking, 30.0)
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < DURATION_S:
            time.sleep(SAMPLE_S)
            snapshot = console.session.snapshot
            assert snapshot is not None
            samples.append((elapsed, snapshot))
            shown.append((elapsed, console.status.content, console.observers_view.content))
            site.act(elapsed)
        setup = console.session.runtime.setup
        refused, dropped = dict(setup.robot.bus.rejected), dict(setup.bearings.inner.dropped)  # type: ignore[attr-defined]
    finally:
        if wc is not None:
            wc.close()
        if console is not None:
            console.stop()
        errors = site.stop()
    assert set(refused) <= {"too old"}, refused  # only what a badly loaded machine may delay
    assert dropped.keys() <= {"too old", "unpaired"}, dropped
    assert all(s.tracking for _, s in samples)  # the operator's start held through the loss
    red_at = check_run(samples, site.events)
    # What the operator reads: the status block is RED naming the stationary camera within 1 s (it is redrawn at
    # 5 Hz: one more period), its row of the observers table has no bearing; after the restart both are clear.
    lost = re.compile(r'data-health="RED".*RED: [^<]*stationary cam', re.S)
    told = next(e for e, status, _ in shown if e > site.events["killed"] and lost.search(status))
    assert told - site.events["killed"] <= 1.0 + SAMPLE_S + 0.2, (told, red_at, site.events)
    stationary_row = re.compile(r"■</span> stationary</td>.*?</tr>", re.S)
    during = [obs for e, _, obs in shown if told + 0.5 <= e < site.events["restarted"]]
    assert during and all("<td>–</td>" in stationary_row.search(obs).group(0) for obs in during)  # type: ignore[union-attr]
    status, observers = shown[-1][1:]
    assert not lost.search(status), status
    assert "<td>–</td>" not in stationary_row.search(observers).group(0)  # type: ignore[union-attr]
    assert "camera node stationary" in errors[-1]


def test_headless_tracks_over_zenoh_and_survives_a_killed_camera_node() -> None:
    site = Site()
    samples: list[tuple[float, Snapshot]] = []

    def on_sample(elapsed: float, snapshot: Snapshot, setup: Setup) -> None:
        samples.append((elapsed, snapshot))
        site.act(elapsed)

    try:
        summary = run_remote(load_scene("paper_room"), DURATION_S,
                             SetupOptions.parse(net=options(site.port), net_wait_s=30.0), on_sample)
    finally:
        errors = site.stop()
    assert set(summary["refused_messages"]) <= {"too old"}, summary  # only what a badly loaded machine may delay
    assert summary["dropped_bearings"].keys() <= {"too old", "unpaired"}, summary
    check_run(samples, site.events)
    assert summary["final_link_ok"]
    assert "camera node stationary" in errors[-1]
