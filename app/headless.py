"""The headless runner: the same pipeline as the console, stepped on a simulated clock, deterministic for a seed.

It runs one robot or a team (every stationary camera and robot of the scene); ``viewpoint team`` is a front end
to it (``app.team_headless``)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from app.events import EventKind, EventLog
from app.metrics import RunMetrics, TeamTally
from app.observations import Observations
from app.pipeline import Pipeline
from app.recording.recorder import Recorder
from app.recording.run import (
    EVENTS_NAME,
    NO_RECORD,
    RecordSpec,
    run_directory,
    say_stopped,
    start_recorder,
    write_metrics,
)
from app.robots import RobotKind, pacer
from app.scenario import ScenarioPlayer
from app.setup import CameraWrap, Setup, SetupOptions, build_setup
from app.warmup import warmup
from core.correspondence import TrackState
from core.errors import ViewpointError
from core.geometry import bearing
from core.limits import CLI_LIMITS
from core.scenario import Action, ScenarioEvent
from core.scene import Ordering, Scene
from drivers.sim.world import SimWorld


class ProgressBar:
    """A one-line progress bar on a terminal (stderr); silent when stderr is not a terminal."""

    def __init__(self, total: float, stream: TextIO = sys.stderr, label: str = ""):
        self.total = total
        self.stream = stream
        self.label = label
        self.enabled = stream.isatty()
        self._shown = -1

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        pct = int(100 * min(done / self.total, 1.0)) if self.total > 0 else 100
        if pct != self._shown:
            self._shown = pct
            bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
            self.stream.write(f"\r{self.label} [{bar}] {pct:3d}% ({done:.1f}/{self.total:.0f} s sim)")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def run_headless(
    scene: Scene,
    duration: float = 120.0,
    seed: int = 0,
    ordering: Ordering | None = None,
    progress: bool = True,
    on_cycle: Callable[[Pipeline, SimWorld], None] | None = None,
    observations: Observations | str = Observations.SIMULATED,
    robot: RobotKind | str = RobotKind.SIM,
    cameras: CameraWrap | None = None,
    start_tracking_at: float = 0.0,
    record: RecordSpec = NO_RECORD,
    team_summary: bool | None = None,
) -> dict:
    """Run ``scene`` for ``duration`` simulated seconds and return the summary metrics (see ``RunMetrics.summary``).

    Tracking is on from the start, or with ``start_tracking_at`` > 0 (s) off until then (the cameras and the vision
    stage run all the time, as in the console). The scene's ``[[events]]`` are played at their times; a scene whose
    first tracking event is ``start_tracking`` is idle until it.

    Stages run at the scene's rates on a simulated clock: physics at ``simulation.physics_rate_hz``, sensing and
    control at ``planner.control_rate_hz``, planning at ``planner.plan_rate_hz``. ``on_cycle`` is called after every
    control cycle (tests use it to observe the run).

    ``observations`` and ``robot`` (enums or their names) choose the set-up (``app.setup``): "vision" renders both
    cameras' images and runs the correspondence on them (the bearings come from real pixels, under drifting light);
    "simulated" takes the true bearings plus Gaussian noise. The summary adds heading errors against the true
    bearings, and for vision the fraction of cycles LOST and the acquisitions. ``cameras``, if given, wraps each
    rendered camera (called with its name and the camera) before the vision stage sees it: tests use it to feed bad
    frames or make a camera vanish.

    ``record`` (default: none) records the run to its run directory (``app.recording.run``): ``run.mcap`` written
    inline after every control cycle (deterministic), ``events.jsonl``, ``scene.toml`` and, at the end,
    ``metrics.json`` with the summary returned. If recording stops early (size cap, disk error) one line says so on
    stderr and the run goes on.

    A scene of several stationary cameras or robots runs them all (``app.pipeline``; every robot has a simulated
    world of its own); the summary's single-robot figures are the first robot's and the first camera's, and
    ``"team"`` holds ``app.metrics.TeamTally``'s (collisions of every robot, each one's visible fraction, κₙ against
    the best single pair). ``team_summary`` adds (True) or leaves out (False) ``"team"`` whatever the scene (None:
    only for more than one camera and one robot).
    """
    _check_arguments(duration, seed, start_tracking_at)
    options = SetupOptions.parse(robot, observations, seed=seed, cameras=cameras)
    if ordering is not None:
        scene = scene.with_planner(ordering=ordering)
    directory = run_directory(record, scene.name) if record.enabled else None
    warmup()
    setup = build_setup(scene, options)
    for note in setup.notes:
        print(f"viewpoint: {note}", file=sys.stderr, flush=True)
    events = EventLog(directory / EVENTS_NAME if directory is not None else None)
    recorder = None

    def stopped(reason: str) -> None:
        say_stopped(reason)
        events.record(EventKind.FAULT, f"recording stopped: {reason}")

    try:
        if directory is not None:
            info = {"duration_s": repr(duration), "start_tracking_at_s": repr(start_tracking_at)}
            recorder = start_recorder(directory, setup, record, stopped, info)
            events.subscribe(recorder.event)
        events.record(EventKind.SESSION, f"headless run of {scene.name} started ({duration:g} s, seed {seed})",
                      scene=scene.name, seed=seed, duration_s=duration)
        team = team_summary if team_summary is not None else len(scene.cameras) + len(scene.robots) > 2
        summary = _loop(setup, pacer(options.robot), duration, progress, on_cycle, start_tracking_at, events,
                        recorder, TeamTally(scene) if team else None)
    finally:
        try:
            if recorder is not None:
                recorder.close()
        finally:
            events.close()
            setup.close()
    if directory is not None:
        write_metrics(directory, summary)
    return summary


def _at(event: ScenarioEvent) -> float:
    return event.at_s


def _check_arguments(duration: float, seed: int, start_tracking_at: float) -> None:
    """Raise a one-line ViewpointError unless the run's arguments are inside ``CLI_LIMITS`` (a bounded run)."""
    if start_tracking_at != 0.0:
        problem = CLI_LIMITS["duration"].problem(start_tracking_at)
        if problem is not None:
            raise ViewpointError(f"start-tracking-at: {problem}")
    for name, value in (("duration", duration), ("seed", seed)):
        problem = CLI_LIMITS[name].problem(value)
        if problem is not None:
            raise ViewpointError(f"{name}: {problem}")


def _loop(
    setup: Setup,
    pace: Callable[[float], None],
    duration: float,
    progress: bool,
    on_cycle: Callable[[Pipeline, SimWorld], None] | None,
    start_tracking_at: float,
    event_log: EventLog,
    recorder: Recorder | None,
    team: TeamTally | None,
) -> dict:
    """The body of :func:`run_headless` once the set-up exists (the caller closes it)."""
    scene, world, vision, bearings = setup.scene, setup.world, setup.vision, setup.bearings
    assert world is not None, "headless runs are simulated"
    events = scene.events
    if start_tracking_at > 0.0:  # the start is one more scripted event, played like the scene's own
        events = tuple(sorted(events + (ScenarioEvent(start_tracking_at, Action.START_TRACKING),), key=_at))
    switches = [e.action for e in events if e.action in (Action.START_TRACKING, Action.STOP_TRACKING)]
    # A run whose first tracking event starts tracking is idle until then.
    starts_idle = bool(switches) and switches[0] is Action.START_TRACKING
    pipeline = Pipeline(scene, setup.robot, bearings, truth=setup.truth, on_map_changed=setup.map_changed,
                        tracking=not starts_idle, events=event_log, extra_robots=setup.extra_robots,
                        views=setup.views)
    worlds = setup.worlds
    player = ScenarioPlayer(scene, events)
    metrics = RunMetrics(scene)
    physics_dt = 1.0 / scene.simulation.physics_rate_hz
    control_dt = 1.0 / scene.planner.control_rate_hz
    plan_dt = 1.0 / scene.planner.plan_rate_hz
    steps = int(round(duration / physics_dt))
    next_control = 0.0
    next_plan = 0.0
    bar = ProgressBar(duration, label=scene.name) if progress else None
    eps = 1e-9
    for k in range(steps + 1):
        now = k * physics_dt
        pace(now)
        if now + eps >= next_control:
            if recorder is not None:
                recorder.now = now  # events of this cycle carry its time
            player.play(pipeline, now)
            t0 = time.perf_counter()
            estimate = pipeline.sense(now)
            subject = world.subject_position()
            truth = {
                "stationary": bearing(scene.camera.position, subject),
                "mobile": bearing((world.pose.x, world.pose.y), subject),
            }
            stationary, mobile = bearings.last
            measured = {"stationary": stationary, "mobile": mobile}
            metrics.bearings({k: None if b is None else b.bearing for k, b in measured.items()}, truth)
            if vision is not None:
                metrics.tracking(vision.status.state is TrackState.LOST, vision.status.acquisitions)
            if now + eps >= next_plan:
                t_plan = time.perf_counter()
                if pipeline.plan(now) is not None:
                    metrics.plan_ms.append((time.perf_counter() - t_plan) * 1e3)
                next_plan += plan_dt
            output = pipeline.control(now, control_dt)
            cycle_ms = (time.perf_counter() - t0) * 1e3
            if recorder is not None and pipeline.snapshot is not None:
                recorder.cycle(pipeline.snapshot, bearings.last)
            robot_xy = (world.pose.x, world.pose.y)
            metrics.control(now, world.occupied, robot_xy, world.subject_position(), estimate, pipeline.tracking,
                            output.decision.leaf.value, cycle_ms)
            if team is not None:
                team.control([w.pose for w in worlds], world.subject_position(), world.occupied, estimate,
                             [out.decision.leaf.value for out in pipeline.outputs], pipeline.guarded)
            if on_cycle is not None:
                on_cycle(pipeline, world)
            next_control += control_dt
            if bar is not None:
                bar.update(now)
        if k == steps:
            break
        for w in worlds:
            w.step(physics_dt)
        state = world.state()
        metrics.physics(state.clearance, state.bumped)
        if team is not None:
            team.physics([w.pose for w in worlds])
    if bar is not None:
        bar.close()
    extra = {} if team is None else {"team": team.summary(
        [w.pose for w in worlds], world.subject_position(), sum(w.bumps for w in worlds),
        pipeline.planner.viewpoints)}
    return metrics.summary(
        duration,
        world.occupied,
        (world.pose.x, world.pose.y),
        world.subject_position(),
        pipeline.settings,
    ) | {"seed": setup.options.seed, "ordering": pipeline.settings.ordering.value,
         "subject_stops_at_s": round(world.walk.end_time, 2)} | extra
