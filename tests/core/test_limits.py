"""The limits table and ``apply_settings``: every change validated, all or nothing, one line per refusal."""

from __future__ import annotations

import math
from dataclasses import MISSING, fields

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.errors import SettingsError, ViewpointError
from core.grid import GridSpec
from core.limits import (
    CAMERA_LIMITS,
    GRID_LIMITS,
    PLANNER_LIMITS,
    ROBOT_LIMITS,
    SIMULATION_LIMITS,
    SUBJECT_LIMITS,
    Limit,
    apply_settings,
    velocity_problem,
)
from core.scene import (
    CameraSpec,
    Ordering,
    PlannerSpec,
    RobotSpec,
    SimulationSpec,
    SubjectSpec,
)

HOSTILE_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 10**400, -1.0, True, False, "0.5", None, [0.5], {}]


def test_every_planner_field_but_the_ordering_has_a_limit() -> None:
    numeric = {f.name for f in fields(PlannerSpec)} - {"ordering"}
    assert set(PLANNER_LIMITS) == numeric


def test_the_defaults_lie_inside_their_limits() -> None:
    spec = PlannerSpec()
    for key, limit in PLANNER_LIMITS.items():
        assert limit.problem(getattr(spec, key)) is None, key


def test_valid_changes_are_applied_with_their_types() -> None:
    spec = apply_settings(PlannerSpec(), {"c": 1, "precision_goals": 12.0, "clearance": np.float64(0.5)})
    assert spec.c == 1.0 and isinstance(spec.c, float)
    assert spec.precision_goals == 12 and isinstance(spec.precision_goals, int)
    assert spec.clearance == 0.5


def test_the_bounds_themselves_are_accepted() -> None:
    for key, limit in PLANNER_LIMITS.items():
        assert getattr(apply_settings(PlannerSpec(), {key: limit.minimum}), key) == limit.minimum
        assert getattr(apply_settings(PlannerSpec(), {key: limit.maximum}), key) == limit.maximum


def test_the_message_names_the_field_the_range_and_the_value() -> None:
    with pytest.raises(SettingsError) as info:
        apply_settings(PlannerSpec(), {"c": math.nan})
    assert str(info.value) == "c: must be a finite number in [0.05, 1.5] m/s, got nan"
    assert isinstance(info.value, ViewpointError)


@pytest.mark.parametrize("key", sorted(PLANNER_LIMITS))
@pytest.mark.parametrize("value", HOSTILE_VALUES, ids=repr)
def test_hostile_values_are_refused_on_one_line(key: str, value: object) -> None:
    with pytest.raises(SettingsError) as info:
        apply_settings(PlannerSpec(), {key: value})
    message = str(info.value)
    assert message.startswith(f"{key}: must be ") and "\n" not in message


def test_a_fractional_goal_count_is_refused() -> None:
    with pytest.raises(SettingsError, match=r"precision_goals: must be an integer in \[1, 500\], got 8.5"):
        apply_settings(PlannerSpec(), {"precision_goals": 8.5})


def test_an_unknown_key_is_refused() -> None:
    with pytest.raises(SettingsError, match=r"^gain: unknown setting \(known: c, "):
        apply_settings(PlannerSpec(), {"gain": 0.5})


def test_the_ordering_accepts_the_enum_or_its_value() -> None:
    spec = PlannerSpec()
    assert apply_settings(spec, {"ordering": Ordering.VISIBILITY_ONLY}).ordering is Ordering.VISIBILITY_ONLY
    assert apply_settings(spec, {"ordering": "precision_only"}).ordering is Ordering.PRECISION_ONLY


@pytest.mark.parametrize("value", ["sideways", "", 3, None, math.nan])
def test_a_bad_ordering_is_refused(value: object) -> None:
    with pytest.raises(SettingsError, match=r"^ordering: must be one of precision_subject_to_visibility, "):
        apply_settings(PlannerSpec(), {"ordering": value})


def test_an_invalid_change_set_changes_nothing() -> None:
    spec = PlannerSpec()
    with pytest.raises(SettingsError, match="^clearance: "):
        apply_settings(spec, {"c": 0.9, "clearance": -1.0})
    assert spec == PlannerSpec()


def test_no_change_returns_an_equal_spec() -> None:
    assert apply_settings(PlannerSpec(), {}) == PlannerSpec()


@given(key=st.sampled_from(sorted(PLANNER_LIMITS)), value=st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_is_applied_if_and_only_if_it_is_inside_the_limit(key: str, value: float) -> None:
    limit = PLANNER_LIMITS[key]
    valid = math.isfinite(value) and limit.minimum <= value <= limit.maximum and (
        not limit.integer or value.is_integer()
    )
    try:
        applied = apply_settings(PlannerSpec(), {key: value})
    except SettingsError:
        assert not valid
    else:
        assert valid and getattr(applied, key) == value


def test_a_limit_describes_itself() -> None:
    assert Limit(0.1, 50.0, "Hz").describe() == "a finite number in [0.1, 50] Hz"
    assert Limit(1, 500, "", integer=True).describe() == "an integer in [1, 500]"


def test_check_returns_a_float_or_raises_value_error() -> None:
    limit = Limit(0.0, 1.0, "m")
    assert limit.check(1) == 1.0
    with pytest.raises(ValueError, match=r"must be a finite number in \[0, 1\] m, got 2"):
        limit.check(2)


@pytest.mark.parametrize(
    "spec, limits",
    [
        (RobotSpec(start=(0.0, 0.0)), ROBOT_LIMITS),
        (CameraSpec(position=(0.0, 0.0)), CAMERA_LIMITS),
        (SubjectSpec(waypoints=((0.0, 0.0),)), SUBJECT_LIMITS),
        (SimulationSpec(), SIMULATION_LIMITS),
        (GridSpec((8, 10), 0.5), GRID_LIMITS),
    ],
    ids=["robot", "camera", "subject", "simulation", "grid"],
)
def test_every_dataclass_default_lies_inside_its_limit(spec: object, limits: dict[str, Limit]) -> None:
    """Loaders return an absent field's default unchecked, so each default must itself be valid. Entries that are
    not fields (counts, derived sizes) are skipped; a tuple field (footprint, origin) is bounded item by item."""
    defaults = {f.name: f.default for f in fields(spec) if f.default is not MISSING}  # type: ignore[arg-type]
    bounded = [(name, limit) for name, limit in limits.items() if name in defaults]
    assert bounded
    for name, limit in bounded:
        value = defaults[name]
        for item in value if isinstance(value, tuple) else (value,):
            assert limit.problem(item) is None, (name, item)


def test_velocity_problem_refuses_non_finite_and_out_of_limit_commands() -> None:
    assert velocity_problem(0.6, -1.2, 0.6, 1.2) is None
    assert velocity_problem(0.6 * (1 + 1e-12), 0.0, 0.6, 1.2) is None  # rounding at the limit is not a fault
    assert velocity_problem(math.nan, 0.0, 0.6, 1.2) == "v must be a finite number, got nan"
    assert velocity_problem(0.0, True, 0.6, 1.2) == "omega must be a finite number, got bool True"
    assert velocity_problem(-0.7, 0.0, 0.6, 1.2) == "|v| must be at most 0.6 m/s, got -0.7"
    assert velocity_problem(0.0, 10**400, 0.6, 1.2) == "omega must be a finite number, got inf"
    assert velocity_problem(0.0, 0.0, math.nan, 1.2) is not None  # broken limits refuse everything
