"""Scripted scenario events: what happens at which time of a run, read from a scene file's ``[[events]]``.

```toml
[[events]]
at_s = 30.0
action = "add_obstacle"     # add_obstacle | remove_obstacle | start_tracking | stop_tracking | estop | reset_estop
                            # | set_ordering
obstacle = { name = "cart", rect_m = [2.0, 3.0, 2.6, 3.4], color = [60, 60, 60] }   # add_obstacle
# name = "cart"             # remove_obstacle: a scene obstacle or one an earlier event added
# ordering = "v"            # set_ordering: a name or short form of core.scene.Ordering
```

Events are plain values; the headless runner and the console turn each into the operator command it stands for
(``app.scenario``), so a scripted event and an operator's click go the same way.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from core.limits import CLI_LIMITS
from core.scene import Obstacle, Ordering
from core.toml_fields import Table

#: At most this many events in one scene (each is one operator command).
MAX_EVENTS = 1000


class Action(enum.Enum):
    """What an event does."""

    ADD_OBSTACLE = "add_obstacle"
    REMOVE_OBSTACLE = "remove_obstacle"
    START_TRACKING = "start_tracking"
    STOP_TRACKING = "stop_tracking"
    ESTOP = "estop"
    RESET_ESTOP = "reset_estop"
    SET_ORDERING = "set_ordering"


@dataclass(frozen=True, slots=True)
class ScenarioEvent:
    """One event at ``at_s`` seconds of the run: an ``obstacle`` to add, the ``name`` of one to remove, or the
    ``ordering`` to set, as its ``action`` needs (the others are None)."""

    at_s: float
    action: Action
    obstacle: Obstacle | None = None
    name: str | None = None
    ordering: Ordering | None = None


#: The short forms of the orderings an event may use, as the CLI's ``--ordering`` takes them.
ORDERING_SHORT = {
    "p<|v": Ordering.PRECISION_SUBJECT_TO_VISIBILITY,
    "v<|p": Ordering.VISIBILITY_SUBJECT_TO_PRECISION,
    "v": Ordering.VISIBILITY_ONLY,
    "p": Ordering.PRECISION_ONLY,
}

#: The extra key each action needs.
_PAYLOAD = {Action.ADD_OBSTACLE: "obstacle", Action.REMOVE_OBSTACLE: "name", Action.SET_ORDERING: "ordering"}


def parse_events(
    top: Table, parse_obstacle: Callable[[Table, str], Obstacle], known_names: set[str]
) -> tuple[ScenarioEvent, ...]:
    """The ``[[events]]`` of scene table ``top``, sorted by time (stable for equal times).

    ``parse_obstacle(table, key)`` reads an obstacle table (the scene's own rules) at ``key`` of an event's table.
    ``known_names`` are the scene's obstacle names: a removal must name one of them or one added before it.
    """
    raw = top.raw("events", [])
    if not isinstance(raw, list):
        top.fail("events", "must be an array of tables ([[events]])")
    if len(raw) > MAX_EVENTS:
        top.fail("events", f"at most {MAX_EVENTS} events, got {len(raw)}")
    events = [_parse_event(type(top)(top.source, f"events[{i}]", item), parse_obstacle) for i, item in enumerate(raw)]
    order = sorted(range(len(events)), key=lambda i: events[i].at_s)
    names = set(known_names)
    for i in order:
        event = events[i]
        if event.action is Action.ADD_OBSTACLE and event.obstacle is not None:
            names.add(event.obstacle.name)
        elif event.action is Action.REMOVE_OBSTACLE and event.name not in names:
            top.fail(f"events[{i}].name", f"no obstacle {event.name!r} exists at {event.at_s:g} s")
    return tuple(events[i] for i in order)


def _parse_event(t: Table, parse_obstacle: Callable[[Table, str], Obstacle]) -> ScenarioEvent:
    at = t.number("at_s", limit=CLI_LIMITS["duration"])
    name = t.string("action")
    actions = {a.value: a for a in Action}
    if name not in actions:
        t.fail("action", f"unknown action {name!r} (one of {', '.join(actions)})")
    action = actions[name]
    payload: dict[str, Any] = {}
    key = _PAYLOAD.get(action)
    if key == "obstacle":
        payload["obstacle"] = parse_obstacle(t, "obstacle")
    elif key == "name":
        payload["name"] = t.string("name")
    elif key == "ordering":
        value = t.string("ordering")
        known = {o.value: o for o in Ordering} | ORDERING_SHORT
        if value not in known:
            t.fail("ordering", f"unknown ordering {value!r} (one of: {', '.join(known)})")
        payload["ordering"] = known[value]
    t.finish()
    return ScenarioEvent(at, action, **payload)
