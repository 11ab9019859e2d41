"""One browser tab's own controls (``client.gui``), built when it connects.

Every callback here only queues: operator commands go to the session (``Session.submit`` / ``Session.teleop``,
which queue for the runtime's control stage), and UI-only changes (layers, edit tool, save, load, unlock) go to the
console's action queue as small closures that the console's updater thread runs. That thread is the one writer of
this panel's state. Controls are gated twice: the gate (``app.console.gate``) refuses a crafted message before viser
applies it, and ``Access`` here refuses a callback from a tab without the token (it also sees them disabled). Each
control's role is declared to the gate (``declared`` lists them so the console can forget them when the tab goes);
an undeclared control is a ``CONTROL``. Slider and number ranges come from ``core.limits.PLANNER_LIMITS``, the same
table the scene loader and the pipeline check, so a value a tab can show is a value the robot accepts.
"""

from __future__ import annotations

import functools
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import viser

from app.console.gate import Role
from app.console.layers import Field, LayerConfig
from app.events import EventKind
from app.pipeline import ChangeSettings, EditCells, SetTracking
from core.limits import PLANNER_LIMITS
from core.scene import Ordering, PlannerSpec

if TYPE_CHECKING:
    from app.console.app import Console

ORDERING_LABELS: dict[str, Ordering] = {
    f"{o.symbol}  ({o.value.replace('_', ' ')})": o for o in Ordering
}
TOOLS = ("off", "add cell", "remove cell", "add rectangle", "remove rectangle")
#: Hand-drive speeds: forward (m/s) and turn (rad/s) at full stick.
DRIVE_V = 0.3
DRIVE_OMEGA = 0.8
#: Map edits a tab can undo, newest last.
UNDO_DEPTH = 50
#: After an operator edits a setting, the panel does not overwrite it from the snapshot for this long (s), so the
#: control does not jump back while the command is on its way.
SYNC_GRACE_S = 1.5


def ordering_label(ordering: Ordering) -> str:
    return next(label for label, o in ORDERING_LABELS.items() if o is ordering)


class ClientPanel:
    """The controls of one client. ``layers``, ``tool`` and ``corner`` are read by the console's updater.

    Without ``controls`` (a replay) the tab gets only its Layers tab: nothing that would act on a robot exists.
    """

    def __init__(self, console: Console, client: viser.ClientHandle, settings: PlannerSpec, controls: bool = True):
        self.console = console
        self.client = client
        self.client_id = client.client_id
        self.layers = LayerConfig()
        self.tool = "off"
        self.corner: tuple[int, int] | None = None
        self.undo: deque[EditCells] = deque(maxlen=UNDO_DEPTH)
        self.ground: Any = None
        self.edited_at: dict[str, float] = {}
        self.gated: list[Any] = []
        self.declared: list[Any] = []
        self.who = f"tab {self.client_id}"
        self.controls = controls
        gui = client.gui
        if not controls:
            self._build_layers(gui, gui.add_tab_group(order=10))
            return
        session = console.session
        allowed = console.access.allowed(self.client_id)

        if console.access.required:
            with gui.add_folder("Access", order=5):
                self.access_note = gui.add_markdown(
                    "**Read-only.** Enter the token printed by `viewpoint console` to use the controls."
                    if not allowed else "Controls unlocked."
                )
                self.token: Any = gui.add_text("Token", "", hint="printed on the console's terminal at start-up")
                unlock = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN)
                unlock.on_click(lambda e: self._queue(self._unlock, self.token.value))
                gui.add_markdown("<small>Off loopback the console is plain HTTP: use it on a trusted network or "
                                 "behind a TLS reverse proxy (README, Security).</small>")
                self._declare(Role.ALWAYS, self.token, unlock)

        tabs = gui.add_tab_group(order=10)
        with tabs.add_tab("Run", viser.Icon.PLAYER_PLAY):
            start = gui.add_button("Start tracking", color="green", icon=viser.Icon.PLAYER_PLAY)
            stop = gui.add_button("Stop tracking", color="gray", icon=viser.Icon.PLAYER_PAUSE)
            reset = gui.add_button("Reset E-STOP", color="yellow", icon=viser.Icon.REFRESH)
            start.on_click(self._guard(lambda e: self._start()))
            stop.on_click(self._guard(lambda e: session.submit(SetTracking(False), self.who)))
            reset.on_click(self._guard(lambda e: session.reset_estop(self.who)))
            self.gated += [start, stop, reset]

        with tabs.add_tab("Planner", viser.Icon.ADJUSTMENTS):
            self.ordering = gui.add_dropdown(
                "Ordering", tuple(ORDERING_LABELS), initial_value=ordering_label(settings.ordering),
                hint="subject-to: the first objective runs in the null space of the second",
            )
            self.c = _slider(gui, "Gain c (m/s)", "c", settings.c)
            limit = PLANNER_LIMITS["precision_goals"]
            self.n = gui.add_number("Precision goals N", _inside(settings.precision_goals, "precision_goals"),
                                    min=int(limit.minimum), max=int(limit.maximum), step=1)
            self.clearance = _slider(gui, "Clearance (m)", "clearance", settings.clearance)
            self.margin = _slider(gui, "Visibility margin (m)", "visibility_margin", settings.visibility_margin)
            self._setting(self.ordering, "ordering", lambda v: ORDERING_LABELS[v])
            self._setting(self.c, "c", float)
            self._setting(self.n, "precision_goals", lambda v: max(1, int(v)))
            self._setting(self.clearance, "clearance", float)
            self._setting(self.margin, "visibility_margin", float)
            self.gated += [self.ordering, self.c, self.n, self.clearance, self.margin]

        self._build_layers(gui, tabs)

        with tabs.add_tab("Map", viser.Icon.MAP):
            self.tool_input = gui.add_dropdown(
                "Click tool", TOOLS, initial_value="off",
                hint="click the floor: cells at once, rectangles by two corner clicks; or shift-drag a box "
                     "to add or remove every cell inside it",
            )
            self.tool_input.on_update(self._guard(lambda e: self._queue(self._tool_changed, self.tool_input.value)))
            self.save_name = gui.add_text("Save as", f"{console.scene.name}_edited")
            undo = gui.add_button("Undo last edit", icon=viser.Icon.ARROW_BACK_UP)
            undo.on_click(self._guard(lambda e: self._queue(console.undo_edit, self)))
            save = gui.add_button("Save scene file", icon=viser.Icon.DEVICE_FLOPPY)
            save.on_click(self._guard(lambda e: self._queue(console.save_scene, self.client, self.save_name.value)))
            self.load_choice = gui.add_dropdown("Scene", tuple(console.scene_names), initial_value=console.scene_label)
            self.load_path = gui.add_text("…or path", "", hint="a scene file path; empty to use the list above")
            load = gui.add_button("Load scene", icon=viser.Icon.FOLDER_OPEN)
            load.on_click(
                self._guard(
                    lambda e: self._queue(
                        console.load_scene, self.client, self.load_path.value or self.load_choice.value
                    )
                )
            )
            self.gated += [self.tool_input, undo, self.save_name, save, self.load_choice, self.load_path, load]

        with tabs.add_tab("Drive", viser.Icon.STEERING_WHEEL):
            gui.add_markdown("Hold a button to drive; release (or 0.5 s without a refresh) stops. Ends tracking.")
            robots = console.scene.robots
            if len(robots) > 1:  # hand drive is for one robot: the first; the others decelerate to a stop
                gui.add_markdown(f"Drives **{robots[0].name}**; the other robots stop while you drive.")
            for label, icon, v, w in (
                ("Forward", viser.Icon.ARROW_UP, DRIVE_V, 0.0),
                ("Turn left", viser.Icon.ROTATE, 0.0, DRIVE_OMEGA),
                ("Turn right", viser.Icon.ROTATE_CLOCKWISE, 0.0, -DRIVE_OMEGA),
                ("Back", viser.Icon.ARROW_DOWN, -0.5 * DRIVE_V, 0.0),
            ):
                button = gui.add_button(label, icon=icon)
                button.on_hold(self._guard(functools.partial(_drive, session, v, w)), callback_hz=10.0)
                # The click arrives on release: stop at once instead of waiting for the deadman.
                button.on_click(self._guard(lambda e: session.teleop(0.0, 0.0)))
                self.gated.append(button)

        self._set_gated(allowed)

    def _build_layers(self, gui: Any, tabs: Any) -> None:
        """The Layers tab: this tab's own view of the floor (which field, which masks) and its colour bar."""
        with tabs.add_tab("Layers", viser.Icon.STACK_2):
            self.field = gui.add_dropdown(
                "Ground field", tuple(f.value for f in Field), initial_value=self.layers.field.value
            )
            self.show_visibility = gui.add_checkbox("Shade cells hidden from the target", self.layers.visibility)
            self.show_goals = gui.add_checkbox("Goal sets", self.layers.goals)
            self.show_cspace = gui.add_checkbox("Configuration-space dilation", self.layers.cspace)
            self.colour_bar = gui.add_html("")
            self.colour_bar_shown = ""
            for handle in (self.field, self.show_visibility, self.show_goals, self.show_cspace):
                handle.on_update(lambda e: self._queue(self._layers_changed))
            self._declare(Role.VIEW, self.field, self.show_visibility, self.show_goals, self.show_cspace)

    # ---- callback plumbing (pool threads): check access, then queue

    def _guard(self, fn: Callable[[Any], object]) -> Callable[[Any], None]:
        def guarded(event: Any) -> None:
            if self.console.access.allowed(event.client_id):
                fn(event)
            else:
                self._queue(self._refuse)

        return guarded

    def _queue(self, fn: Callable[..., object], *args: Any) -> None:
        self.console.queue(lambda: fn(*args))

    def _declare(self, role: Role, *handles: Any) -> None:
        for handle in handles:
            self.console.gate.declare(handle, role)
            self.declared.append(handle)

    def _start(self) -> None:
        session = self.console.session
        if session.latch.engaged:
            self.client.add_notification(
                "E-STOP is engaged", "Press Reset E-STOP first; tracking does not start while E-stopped.",
                color="red", auto_close_seconds=6.0,
            )
            return
        session.submit(SetTracking(True), self.who)

    def _setting(self, handle: Any, key: str, convert: Callable[[Any], Any]) -> None:
        def changed(event: Any) -> None:
            value = convert(handle.value)
            snap = self.console.session.snapshot
            if snap is not None and getattr(snap.settings, key) == value:
                return  # the value the panel was synced to, not an operator change
            self.console.session.submit(ChangeSettings(((key, value),)), self.who)
            self._queue(self._note_edit, key)

        handle.on_update(self._guard(changed))

    # ---- updater-thread side

    def _note_edit(self, key: str) -> None:
        self.edited_at[key] = time.monotonic()

    def _refuse(self) -> None:
        self.client.add_notification(
            "Read-only", "Enter the token (Access) to use the controls; E-STOP works for everyone.",
            auto_close_seconds=4.0, color="gray",
        )

    def _unlock(self, token: str) -> None:
        access, session = self.console.access, self.console.session
        # viser 1.1.1 has no password input: the field is cleared after every attempt so the token never stays on
        # screen (and this tab's field is its own: no other tab ever sees it).
        self.token.value = ""
        wait = access.locked_out_for()
        if wait > 0:
            session.refused(self.who, "token attempt refused: too many wrong tokens")
            self.client.add_notification("Too many attempts", f"Try again in {wait:.0f} s.", auto_close_seconds=4.0,
                                         color="red")
        elif access.unlock(self.client_id, token):
            self._set_gated(True)
            self.access_note.content = "Controls unlocked."
            session.events.record(EventKind.OPERATOR, f"controls unlocked by {self.who}", source=self.who)
        else:
            session.refused(self.who, "wrong token")
            self.client.add_notification("Wrong token", "The controls stay read-only.", auto_close_seconds=4.0,
                                         color="red")

    def _set_gated(self, enabled: bool) -> None:
        for handle in self.gated:
            handle.disabled = not enabled

    def _layers_changed(self) -> None:
        self.layers = LayerConfig(
            field=Field(self.field.value),
            visibility=bool(self.show_visibility.value),
            goals=bool(self.show_goals.value),
            cspace=bool(self.show_cspace.value),
        )
        self.console.request_redraw()

    def _tool_changed(self, tool: str) -> None:
        self.tool = tool
        self.corner = None

    def sync(self, settings: PlannerSpec) -> None:
        """Show settings changed elsewhere (another tab, a scene load), except ones this tab just edited."""
        if not self.controls:
            return
        now = time.monotonic()
        rows: tuple[tuple[str, Any, object], ...] = (
            ("ordering", self.ordering, ordering_label(settings.ordering)),
            ("c", self.c, settings.c),
            ("precision_goals", self.n, settings.precision_goals),
            ("clearance", self.clearance, settings.clearance),
            ("visibility_margin", self.margin, settings.visibility_margin),
        )
        for key, handle, value in rows:
            if now - self.edited_at.get(key, -1e9) > SYNC_GRACE_S and handle.value != value:
                handle.value = value


def _drive(session: Any, v: float, omega: float, event: Any) -> None:
    """A drive button's hold callback: hand drive at (v m/s, omega rad/s), refreshed while held."""
    session.teleop(v, omega)


def _inside(value: float, key: str) -> float:
    """``value`` clamped into its limit, so a panel always builds (viser refuses an initial value off its range)."""
    limit = PLANNER_LIMITS[key]
    return min(max(value, limit.minimum), limit.maximum)


def _slider(gui: Any, label: str, key: str, value: float) -> Any:
    """A slider over ``PLANNER_LIMITS[key]`` in steps of 0.05 (the limits are multiples of it)."""
    limit = PLANNER_LIMITS[key]
    return gui.add_slider(label, min=limit.minimum, max=limit.maximum, step=0.05, initial_value=_inside(value, key))
