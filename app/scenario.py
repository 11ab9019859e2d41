"""Plays a scene's scripted events (``core.scenario``) into a pipeline as the operator commands they stand for.

An event and an operator's click take the same path (``Pipeline.submit``), so E-STOP engages at once and the rest
is applied by the next control cycle, with the same checks and event-log lines. The headless runner calls
:meth:`ScenarioPlayer.play` every control cycle; the console's runtime can do the same on the wall clock.
"""

from __future__ import annotations

from app.pipeline import ChangeSettings, EditCells, EStop, OperatorCommand, Pipeline, ResetEStop, SetTracking
from core.scenario import Action, ScenarioEvent
from core.scene import Obstacle, Scene, rasterize


class ScenarioPlayer:
    """The events of ``scene`` (or ``events``, sorted by time), each played once when its time has come."""

    def __init__(self, scene: Scene, events: tuple[ScenarioEvent, ...] | None = None):
        self.scene = scene
        self._events = list(scene.events if events is None else events)
        self._next = 0
        # Obstacles by name, for removals: the scene's, then those the events add.
        self._obstacles: dict[str, Obstacle] = {ob.name: ob for ob in scene.obstacles}

    def due(self, now: float) -> list[OperatorCommand]:
        """The commands of the events not yet played whose time ``at_s`` is at or before ``now`` (s)."""
        commands: list[OperatorCommand] = []
        while self._next < len(self._events) and self._events[self._next].at_s <= now + 1e-9:
            commands.append(self._command(self._events[self._next]))
            self._next += 1
        return commands

    def play(self, pipeline: Pipeline, now: float) -> None:
        """Submit the commands due at ``now`` (s) to ``pipeline``."""
        for command in self.due(now):
            pipeline.submit(command)

    def _command(self, event: ScenarioEvent) -> OperatorCommand:
        action = event.action
        if action is Action.ADD_OBSTACLE:
            assert event.obstacle is not None
            self._obstacles[event.obstacle.name] = event.obstacle
            return EditCells(self._cells(event.obstacle), True)
        if action is Action.REMOVE_OBSTACLE:
            assert event.name is not None
            return EditCells(self._cells(self._obstacles.pop(event.name)), False)
        if action is Action.SET_ORDERING:
            return ChangeSettings((("ordering", event.ordering),))
        switches: dict[Action, OperatorCommand] = {
            Action.START_TRACKING: SetTracking(True),
            Action.STOP_TRACKING: SetTracking(False),
            Action.ESTOP: EStop(),
            Action.RESET_ESTOP: ResetEStop(),
        }
        return switches[action]

    def _cells(self, obstacle: Obstacle) -> tuple[tuple[int, int], ...]:
        """The grid cells ``(ix, iy)`` the obstacle covers."""
        iy, ix = (rasterize(self.scene.grid, (obstacle,)) > 0).nonzero()
        return tuple(zip(ix.tolist(), iy.tolist(), strict=True))

