"""The recorder's parts on their own: the codec round-trips any message exactly (hypothesis), the sink closes a
chunk on time and keeps its cap, and the console's threaded recorder never blocks its caller (no sleeps: a blocked
writer is an Event the test releases)."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
from pathlib import Path

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.recording import codec
from app.recording.messages import CycleExtras, PlanRecord, VisionSummary
from app.recording.recorder import QUEUE_SIZE, Rates, Recorder, ThreadedRecorder
from app.recording.sink import FLUSH_PERIOD_S, McapSink
from core.compose import Decision, Leaf
from core.messages import Bearing, TargetEstimate, TargetState
from core.scene import load_scene

floats = st.floats(allow_nan=True, allow_infinity=True)
pairs = st.tuples(floats, floats)
estimates = st.builds(
    TargetEstimate, st.none() | pairs, floats, st.sampled_from(TargetState), st.none() | floats,
    st.none() | floats, st.text(max_size=30), st.none() | pairs, st.none() | st.tuples(pairs, pairs),
    st.none() | floats,
)
decisions = st.builds(Decision, st.sampled_from(Leaf), pairs, st.none() | pairs, floats, st.text(max_size=10),
                      st.text(max_size=10))
bearings = st.builds(Bearing, st.sampled_from(["stationary", "mobile"]), pairs, floats, floats, floats)
extras = st.builds(CycleExtras, st.none() | floats, st.none() | bearings, st.none() | bearings,
                   st.none() | st.builds(VisionSummary, st.text(max_size=8), st.text(max_size=30),
                                         st.none() | floats, st.integers(0, 2**40), st.booleans(), st.booleans()))


@settings(max_examples=200, deadline=None)
@given(st.one_of(estimates.map(lambda v: (v, TargetEstimate)), decisions.map(lambda v: (v, Decision)),
                 extras.map(lambda v: (v, CycleExtras))))
def test_any_message_round_trips_exactly_through_strict_json_and_fits_its_schema(case) -> None:
    value, kind = case
    text = json.dumps(codec.encode(value, kind), allow_nan=False)  # strict JSON: NaN and inf as strings
    back = codec.decode(json.loads(text), kind)
    assert repr(back) == repr(value)  # exact floats (NaN included), tuples as tuples, enums as enums
    jsonschema.validate(json.loads(text), codec.schema(kind))


@pytest.mark.parametrize(("data", "kind"), [
    ({"stamp": 1.0}, PlanRecord),  # fields missing
    ("NaN?", float), (True, float), ("3", int), (1.5, int), (1, bool), ([1.0], tuple[float, float]),
    ({"a": "x"}, dict[str, int]), (7, str),
])
def test_data_that_does_not_fit_is_refused(data, kind) -> None:
    with pytest.raises((ValueError, TypeError, KeyError)):
        codec.decode(data, kind)


@settings(max_examples=50, deadline=None)
@given(estimates)
def test_a_field_with_a_default_missing_from_an_older_file_reads_as_its_default(value) -> None:
    # A file written before a defaulted field existed (a Snapshot before ``observers``): it decodes to the default;
    # a field without a default is still required.
    data = codec.encode(value, TargetEstimate)
    for f in dataclasses.fields(TargetEstimate):
        older = {k: v for k, v in data.items() if k != f.name}
        if f.default is dataclasses.MISSING:
            with pytest.raises(KeyError):
                codec.decode(older, TargetEstimate)
        else:
            back = codec.decode(older, TargetEstimate)
            assert repr(back) == repr(dataclasses.replace(value, **{f.name: f.default}))


def test_an_unsupported_type_fails_when_its_schema_is_built() -> None:
    import numpy as np

    with pytest.raises(TypeError, match="no JSON schema"):
        codec.schema(np.ndarray)


class FakeWall:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _sink(path: Path, max_bytes: int = 10**7, wall: FakeWall | None = None) -> tuple[McapSink, list[str]]:
    stops: list[str] = []
    return McapSink(path, max_bytes, {"format_version": "1"}, {}, stops.append, wall=wall or FakeWall()), stops


def test_a_chunk_reaches_the_file_once_the_flush_period_passed_on_either_clock(tmp_path) -> None:
    wall = FakeWall()
    sink, _ = _sink(tmp_path / "a.mcap", wall=wall)
    start = sink.size
    sink.write("/events", 1, b'{"x":1}')
    sink.tick(0.0)
    assert sink.size == start, "within the period the chunk stays open"
    sink.tick(FLUSH_PERIOD_S)  # the run clock passed it
    assert sink.size > start
    grown = sink.size
    sink.write("/events", 2, b'{"x":2}')
    wall.now += FLUSH_PERIOD_S  # the wall clock passed it, the run clock stood still (a stalled console)
    sink.tick(FLUSH_PERIOD_S)
    assert sink.size > grown
    sink.close()
    sink.close()  # idempotent


def test_the_cap_is_never_passed_and_stops_once(tmp_path) -> None:
    path = tmp_path / "capped.mcap"
    sink, stops = _sink(path, max_bytes=40_000)
    written = sum(sink.write("/events", k, json.dumps({"k": k, "pad": "x" * 200}).encode()) for k in range(2000))
    assert 0 < written < 2000 and stops == ["size cap of 0.04 MB reached"] and not sink.open
    assert path.stat().st_size <= 40_000
    assert not sink.write("/events", 1, b"{}"), "nothing after the stop"
    with pytest.raises(ValueError):
        _sink(tmp_path / "zero.mcap", max_bytes=0)
    with pytest.raises(FileExistsError):
        _sink(path)


class BlockingSink:
    """A sink whose writes wait until the test releases them: a disk that hangs."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()
        self.writes = 0
        self.open = True
        self.stopped = None

    def write(self, topic: str, ns: int, data: bytes, sequence: int = 0) -> bool:
        self.entered.set()
        self.release.wait()
        self.writes += 1
        return True

    def tick(self, run_time: float) -> None:
        pass

    def stop(self, reason: str) -> None:
        self.stopped = reason

    def close(self) -> None:
        self.open = False


def test_the_threaded_recorder_never_blocks_the_caller_on_a_hung_disk() -> None:
    sink = BlockingSink()
    recorder = Recorder(sink, load_scene("paper_room"), 0, Rates(0.0, 1.0))  # type: ignore[arg-type]
    threaded = ThreadedRecorder(recorder, clock=lambda: 0.0)
    threaded.event({"kind": "operator", "message": "first"})
    assert sink.entered.wait(5.0), "the writer thread took the first item and hangs in write"
    for k in range(QUEUE_SIZE + 100):  # returns at once each time: the queue fills, the rest is dropped
        threaded.event({"kind": "operator", "message": f"{k}"})
    assert threaded.dropped == 100
    sink.release.set()
    threaded.close()
    assert sink.writes == 1 + QUEUE_SIZE + 2  # the first, the queue, the "dropped" note and the closing entry
    assert not sink.open


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-6, 1e3), st.floats(1e-6, 1e3), st.floats(-math.pi, math.pi))
def test_the_covariance_disc_has_the_ellipses_axes_and_direction(major: float, minor: float, angle: float) -> None:
    import numpy as np

    from app.recording.recorder import covariance_disc

    big, small = max(major, minor), min(major, minor)
    rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    cov = rotation @ np.diag([big, small]) @ rotation.T
    disc = covariance_disc(1.0, 2.0, ((cov[0, 0], cov[0, 1]), (cov[1, 0], cov[1, 1])), True)
    assert disc["size"]["x"] == pytest.approx(4 * math.sqrt(big), rel=1e-6)
    assert disc["size"]["y"] == pytest.approx(4 * math.sqrt(small), rel=1e-4, abs=1e-6)
    if big > small * (1 + 1e-3):  # the direction is defined: the disc's x axis is the major axis (mod pi)
        q = disc["pose"]["orientation"]
        yaw = 2 * math.atan2(q["z"], q["w"])
        assert abs(math.sin(yaw - angle)) < 1e-3


def test_a_covariance_that_is_not_one_gives_the_plain_disc() -> None:
    from app.recording.recorder import covariance_disc

    for cov in (None, ((math.nan, 0.0), (0.0, 1.0)), ((1.0, 0.0), (0.0, -1.0)), ((math.inf, 0.0), (0.0, 1.0))):
        assert covariance_disc(0.0, 0.0, cov, False)["size"] == {"x": 0.2, "y": 0.2, "z": 0.05}


def test_a_writer_stuck_past_the_close_timeout_finishes_the_file_itself() -> None:
    sink = BlockingSink()
    recorder = Recorder(sink, load_scene("paper_room"), 0, Rates(0.0, 1.0))  # type: ignore[arg-type]
    threaded = ThreadedRecorder(recorder, clock=lambda: 0.0)
    threaded.event({"kind": "operator", "message": "first"})
    assert sink.entered.wait(5.0)
    threaded.close(timeout=0.05)  # returns although the writer hangs; nothing else touches the file meanwhile
    assert sink.open and sink.writes == 0
    sink.release.set()
    threaded._thread.join(5.0)
    assert not sink.open and sink.writes == 2, "the first entry, then the closing one, from the writer's thread"
