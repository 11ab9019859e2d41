"""``viewpoint headless --zenoh``: the console's wall-clock runtime on a site's nodes, without a browser.

Nodes run on the wall clock, so this is the console's ``Runtime`` (a thread per stage), not the headless runner's
simulated clock: it tracks from the start for ``duration`` wall seconds, samples the snapshot at
:data:`SAMPLE_HZ` and returns a summary (fractions of samples; seconds on the wall clock). It records nothing.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable

from app.net.camera import RemoteBearings
from app.net.robot import RemoteRobot
from app.pipeline import Snapshot
from app.runtime import Runtime
from app.setup import Setup, SetupOptions, build_setup
from app.warmup import warmup
from core.health import Level
from core.messages import TargetState
from core.scene import Scene

#: How often the run's snapshot is sampled for the summary (Hz).
SAMPLE_HZ = 10.0


def run_remote(scene: Scene, duration: float, options: SetupOptions,
               on_sample: Callable[[float, Snapshot, Setup], None] | None = None) -> dict[str, object]:
    """Run ``scene`` on the nodes of ``options.net`` for ``duration`` s and summarise. ``on_sample`` is called with
    the elapsed time (s), each sampled snapshot and the set-up (tests act on the nodes from it)."""
    assert options.net is not None
    warmup()
    setup = build_setup(scene, options)
    runtime = Runtime(setup, tracking=True)
    states: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    red: Counter[str] = Counter()
    samples = 0
    period = 1.0 / SAMPLE_HZ
    try:
        runtime.start()
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < duration:
            time.sleep(period)
            snapshot = runtime.pipeline.snapshot
            if snapshot is None:
                continue
            samples += 1
            estimate = snapshot.estimate
            states[(estimate.state if estimate is not None else TargetState.LOST).value] += 1
            if estimate is not None and not estimate.ok:
                reasons[estimate.reason.split(":")[0]] += 1
            health = snapshot.health
            gauges = {"stationary_camera": health.stationary_camera, "mobile_camera": health.mobile_camera,
                      "robot_link": health.link}
            for name, gauge in gauges.items():
                red[name] += gauge.level is Level.RED
            if on_sample is not None:
                on_sample(elapsed, snapshot, setup)
    finally:
        runtime.stop()
    robot, bearings = setup.robot, setup.bearings.inner
    assert isinstance(robot, RemoteRobot) and isinstance(bearings, RemoteBearings)
    n = max(samples, 1)
    return {
        "duration_s": round(duration, 3),
        "samples": samples,
        "ok_fraction": round(states[TargetState.OK.value] / n, 3),
        "lost_fraction": round(states[TargetState.LOST.value] / n, 3),
        "target_states": {state.value: states[state.value] for state in TargetState},
        "not_ok_reasons": dict(reasons.most_common(5)),
        **{f"{name}_red_s": round(count * period, 2) for name, count in red.items()},
        "refused_messages": dict(robot.bus.rejected),
        "dropped_bearings": dict(bearings.dropped),
        "final_link_ok": runtime.pipeline.robot.status().link_ok,
    }
