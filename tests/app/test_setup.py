"""The one set-up factory (app.setup): typed options parsed once, one error family, the same hook for map edits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.observations import Observations
from app.robots import RobotKind
from app.setup import BearingTap, Setup, SetupOptions, build_setup
from app.vision import VisionBearings
from core.errors import ViewpointError
from core.messages import Pose2D
from drivers.sim.observations import SimulatedBearings


def test_the_default_is_the_simulated_base_on_simulated_bearings(scene) -> None:
    setup = build_setup(scene)
    try:
        assert isinstance(setup, Setup) and setup.options == SetupOptions()
        assert isinstance(setup.bearings, BearingTap) and isinstance(setup.bearings.inner, SimulatedBearings)
        assert setup.world is not None and setup.truth is not None and setup.true_speed is not None
        assert setup.observations is Observations.SIMULATED and setup.vision is None and setup.notes == ()
    finally:
        setup.close()


def test_vision_puts_the_vision_stage_behind_the_tap(scene) -> None:
    setup = build_setup(scene, SetupOptions(observations=Observations.VISION))
    try:
        assert setup.observations is Observations.VISION
        assert isinstance(setup.vision, VisionBearings) and setup.bearings.inner is setup.vision
    finally:
        setup.close()


def test_the_tap_keeps_the_last_pair_it_passed_on(scene) -> None:
    setup = build_setup(scene)
    try:
        assert setup.bearings.last == (None, None)
        pair = setup.bearings.step(Pose2D(1.0, 1.0, 0.0), 0.0)
        assert setup.bearings.last is pair and pair[0] is not None and pair[0].camera == "stationary"
    finally:
        setup.close()


def test_a_map_edit_reaches_the_world_as_a_copy_and_the_vision_stage(scene) -> None:
    setup = build_setup(scene, SetupOptions(observations=Observations.VISION))
    try:
        edited = scene.obstacle_mask().copy()
        edited[5, 5] = True
        setup.map_changed(edited)
        assert setup.world is not None and setup.world.occupied[5, 5]
        assert setup.world.occupied is not edited, "the world's map must not alias the pipeline's"
        assert setup.vision is not None and setup.vision.occupied is edited
    finally:
        setup.close()


@pytest.mark.parametrize(("names", "kinds"), [
    (("sim", "vision"), (RobotKind.SIM, Observations.VISION)),
    (("sim-rflex", "simulated"), (RobotKind.SIM_RFLEX, Observations.SIMULATED)),
    (("sim", "ideal"), (RobotKind.SIM, Observations.SIMULATED)),
])
def test_names_parse_to_enums_once(names: tuple[str, str], kinds: tuple[RobotKind, Observations]) -> None:
    options = SetupOptions.parse(*names, rig="lab.rig.toml", seed=3)
    assert (options.robot, options.observations) == kinds
    assert options.robot is kinds[0] and options.observations is kinds[1]
    assert str(options.rig) == "lab.rig.toml" and options.seed == 3


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"robot": "roomba"}, "--robot roomba: unknown (one of: sim, sim-rflex)"),
    ({"observations": "sonar"}, "observations: unknown observations 'sonar'"),
    ({"robot": "x" * 10_000}, "--robot " + "x" * 40 + ": unknown"),
    ({"observations": ""}, "observations: unknown observations ''"),
])
def test_bad_names_are_one_viewpoint_error_line(kwargs: dict[str, str], words: str) -> None:
    with pytest.raises(ViewpointError) as err:
        SetupOptions.parse(**kwargs)
    assert words in str(err.value) and "\n" not in str(err.value) and len(str(err.value)) < 200


@given(st.text(max_size=60))
def test_any_text_is_a_kind_or_one_error_line(text: str) -> None:
    for parse in (RobotKind.parse, Observations.parse):
        try:
            kind = parse(text)
        except ViewpointError as exc:
            assert "\n" not in str(exc).replace(text, "") and len(str(exc)) < 300
        else:
            assert kind.value == ("simulated" if text == "ideal" else text)


def test_a_missing_rig_is_one_line(scene, tmp_path) -> None:
    with pytest.raises(ViewpointError) as err:
        build_setup(scene, SetupOptions(rig=tmp_path / "lab.toml"))
    assert "lab.toml: file not found" in str(err.value) and "\n" not in str(err.value)


def test_close_runs_the_closers_even_when_the_robot_fails(scene) -> None:
    closed: list[str] = []

    class Failing:
        def close(self) -> None:
            raise OSError("port gone")

    base = build_setup(scene)
    base.close()
    setup = Setup(scene, SetupOptions(), Failing(), base.bearings, None, Observations.SIMULATED,  # type: ignore[arg-type]
                  closers=(lambda: closed.append("camera"),))
    with pytest.raises(OSError):
        setup.close()
    assert closed == ["camera"]
    assert setup.truth is None and setup.true_speed is None
    setup.map_changed(np.zeros((2, 2), dtype=bool))  # no world, no vision: nothing to tell, no error
