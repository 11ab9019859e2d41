"""The viser operator console: a shared 3D view of the room, a status block, telemetry, and per-tab controls.

Threads: viser's own (event loop and callback pool), the runtime's stage threads, and one updater thread here. viser
callbacks only queue (operator commands to the runtime, UI actions to ``Console.actions``). The updater is the one
writer of everything the console shows and of the per-tab panel state: it drains the action queue and pushes the
latest snapshot to viser at ``POSE_HZ`` (poses, rays), every ``STATUS_EVERY``-th tick (status, plots) and every
``FIELD_EVERY``-th tick or on an edit (ground images, trails, camera views). It never opens ``server.atomic()``:
image encoding happens in the setters, and an
atomic block would hold every client's messages while it ran.
"""

from __future__ import annotations

import errno
import logging
import math
import queue
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from app.console.gate import Gate, OriginPolicy, Role, gated_server
from app.console.layers import (
    CAMERA,
    OBSTACLE,
    ROBOT,
    TARGET,
    TRUTH,
    GroundPainter,
    History,
    LayerConfig,
    Trail,
    circle_segments,
    colour_bar_html,
    ellipse_segments,
    obstacle_mesh,
    polyline_segments,
    quad_cells,
    ray_to_ground,
    rectangle_cells,
    screen_rect_to_ground,
)
from app.console.panel import ClientPanel
from app.console.security import Access, refuse_share_tunnel
from app.console.session import Session
from app.console.source import ViewSource
from app.console.status import OBSERVER_COLOURS, events_html, observers_html, status_html
from app.pipeline import EditCells, ObserverKind, Snapshot
from app.recording.run import RecordSpec
from app.runtime import LoopStats, Runtime
from app.setup import Setup
from core.errors import ViewpointError
from core.scene import RobotSpec, Scene
from core.scene import load_scene as read_scene

log = logging.getLogger("viewpoint")

#: A tab's camera at a gesture: position (m), orientation wxyz, vertical field of view (rad), aspect (w / h).
CameraView = tuple[tuple[float, float, float], tuple[float, float, float, float], float, float]

POSE_HZ = 10.0
#: Status and plots every 2nd tick (5 Hz), ground images, trails and camera views every 3rd (3.3 Hz).
STATUS_EVERY = 2
FIELD_EVERY = 3
#: Obstacles are drawn as boxes this tall (m); clicks first try their tops so editing from an angle hits the cell seen.
OBSTACLE_HEIGHT = 0.3
#: The colour of the robot's commanded-velocity arrow.
VELOCITY = (24, 150, 60)
#: Esc anywhere, or Space outside a text field, presses E-STOP in every tab. viser has no keyboard API, so this is a
#: script in the console's own HTML (run once per tab through an image's onerror): it clicks the E-STOP button, so
#: the press takes the button's own path (the gate, the latch) and nothing new is exposed to other pages.
KEYBOARD_ESTOP_HTML = (
    '<span style="font-size:11px;color:#667">Esc or Space: E-STOP</span>'
    '<img src="data:," alt="" style="display:none" onerror="if (!window.__viewpointEstopKeys) {'
    "window.__viewpointEstopKeys = true; window.addEventListener('keydown', function (e) {"
    "var t = e.target, typing = t && (t.tagName === 'INPUT' || t.tagName === 'TEXTAREA' || t.isContentEditable);"
    "if (e.key !== 'Escape' && !(e.code === 'Space' && !typing)) return;"
    "var b = Array.prototype.find.call(document.querySelectorAll('button'), function (x) {"
    "return x.textContent.trim() === 'E-STOP'; });"
    "if (b) { e.preventDefault(); b.click(); } }, true); }\">"
)
#: What every tab sees under the status: the markers and floor colours of the 3-D view.
MARKER_LEGEND = (
    '<div style="font-size:11px;line-height:1.5">'
    '<span style="color:#f58214">■</span> robot '
    '<span style="color:#d71e23">●</span> estimate (grey: not a good fix) '
    '<span style="color:#781414">○</span> true person (simulation) '
    '<span style="color:#2870dc">▮</span> stationary camera<br>'
    '<span style="color:#3a3c44">■</span> obstacle '
    '<span style="color:#babeca">■</span> c-space '
    '<span style="color:#1eaa46">□</span> dominant goals '
    '<span style="color:#18963c">■</span> final goals · lines: rays to the estimate, trails, velocity (green)'
    "</div>"
)
#: Under the camera views: what the robot camera's overlay means.
HEATMAP_LEGEND = (
    '<div style="font-size:11px;line-height:1.4">Robot camera: <span style="color:#00b4d8">cyan box</span> the '
    "search area, its colours the histogram-intersection score of each window there (blue low, red high), "
    '<span style="color:#ff2828">red box</span> the best window. Stationary camera: '
    '<span style="color:#e6b800">yellow box</span> the detected motion blob.</div>'
)
#: UI actions waiting for the updater at most (callbacks beyond it are dropped: a flood cannot grow memory).
ACTION_QUEUE = 512
#: Event-log entries shown in the console.
EVENTS_SHOWN = 6
#: Camera views are sent at most this wide (px) as JPEG: small enough that encoding stays well under a millisecond.
CAMERA_VIEW_WIDTH = 480


def _yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


class RateCounter:
    """Counts events and reports their rate over the last few seconds (updater figures for the benchmark)."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self._times: deque[float] = deque()

    def tick(self, now: float) -> None:
        self._times.append(now)
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()

    def hz(self) -> float:
        t = list(self._times)
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0


class Console:
    """The view: serves one session to any number of browser tabs, drawing only what snapshots say.

    The :class:`~app.console.session.Session` owns the runtime (replaced when the operator loads a scene), the E-STOP
    latch and the event log; panels act through it. ``make_setup(scene)`` builds a scene's robot and bearings with
    the command-line options. Every connection passes the :class:`~app.console.gate.Gate` (Host, Origin, value-only
    GUI updates, rate limits). ``port=0`` takes any free port; a busy or unbindable port is a ``ViewpointError``
    (viser would silently move to the next port, and two consoles could then drive one robot).

    ``source`` replaces the live session with another snapshot source (``app.console.replay.ReplaySource``): the
    same view, without the controls that act on a robot (E-STOP, the Run, Planner, Map and Drive tabs, floor
    clicks); ``make_setup`` is then unused.
    """

    def __init__(
        self,
        scene: Scene,
        make_setup: Callable[[Scene], Setup] | None,
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
        save_dir: Path | None = None,
        runs_dir: Path | None = None,
        allowed_hosts: tuple[str, ...] = (),
        allowed_origins: tuple[str, ...] = (),
        source: ViewSource | None = None,
        record: RecordSpec | None = None,
    ):
        check_bindable(host, port)
        self._session: Session | None = None
        self.source: ViewSource
        if source is None:
            if make_setup is None:
                raise ValueError("Console: a live console needs make_setup")
            self._session = self.source = Session(scene, make_setup, save_dir=save_dir, runs_dir=runs_dir,
                                                  record=record)
        else:
            self.source = source
        self.controls = self._session is not None
        #: Called on the updater thread every tick, after the queued actions (a replay moves its timeline here).
        self.on_tick: Callable[[], None] | None = None
        self.host = host
        self.access = Access(host, token)
        self.actions: queue.Queue[Callable[[], object]] = queue.Queue(maxsize=ACTION_QUEUE)
        self.panels: dict[int, ClientPanel] = {}
        self.rates = {k: RateCounter() for k in ("poses", "status", "fields")}
        self._stop = threading.Event()
        self._redraw = True
        self._thread: threading.Thread | None = None
        self._told_recording_stop: str | None = None

        self.gate = Gate(OriginPolicy.build(allowed_hosts, allowed_origins), lambda cid: self.access.allowed(cid),
                         on_refused=self._refused)
        self.server = gated_server(self.gate, host=host, port=port, label="viewpoint", verbose=False)
        if port != 0 and self.server.get_port() != port:
            bound = self.server.get_port()
            self.server.stop()
            self.source.stop()
            raise ViewpointError(f"--port {port}: in use (viser would have moved to {bound}); is another console "
                                 "running?")
        refuse_share_tunnel(self.server)
        self.server.gui.configure_theme(
            show_share_button=False, show_logo=False, control_width="large", brand_color=ROBOT, dark_mode=False
        )
        self._build_shared_gui()
        self._build_scene()
        if self.controls:
            self.server.scene.on_click()(self._on_click)
            self.server.scene.on_rect_select(modifier="shift")(self._on_rect_select)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    # ---- identity

    @property
    def session(self) -> Session:
        """The live session (the controls act through it); a replay console has none."""
        if self._session is None:
            raise RuntimeError("a replay console has no live session")
        return self._session

    @property
    def runtime(self) -> Runtime:
        """The session's running runtime, for tests and benchmarks; the view itself reads only snapshots."""
        return self.session.runtime

    @property
    def scene(self) -> Scene:
        return self.source.scene

    @property
    def scene_names(self) -> list[str]:
        return self.session.scene_names

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        shown = socket.gethostname() if self.host in ("0.0.0.0", "::") else self.host
        shown = f"[{shown}]" if ":" in shown else shown
        return f"http://{shown}:{self.port}"

    @property
    def scene_label(self) -> str:
        return self.scene.name if self.scene.name in self.scene_names else self.scene_names[0]

    # ---- construction (main thread, before any client)

    def _build_shared_gui(self) -> None:
        gui = self.server.gui
        if self.controls:
            self._build_estop()
        self.status = gui.add_html(status_html(None, {}), order=1)
        gui.add_html(MARKER_LEGEND, order=2)
        self.observers_view = gui.add_html(observers_html(None), order=3)
        self.camera_folder = gui.add_folder("Camera views", order=60)
        with self.camera_folder:
            self.camera_note = gui.add_markdown("")
            gui.add_html(HEATMAP_LEGEND)
            self.camera_images: dict[str, Any] = {}
        with gui.add_folder("Telemetry", order=70):
            self.history = History(("kappa", "V", "speed", "cmd", "error", "control", "sense", "plan", "physics"))
            blank = (np.zeros(1), np.zeros(1))

            def plot(title: str, labels: tuple[tuple[str, str], ...]) -> Any:
                series = (uplot.Series(label="t (s)"),) + tuple(
                    uplot.Series(label=label, stroke=colour, width=2) for label, colour in labels
                )
                scales = {"x": uplot.Scale(time=False, auto=True)}
                return gui.add_uplot(blank + (np.zeros(1),) * (len(labels) - 1), series, title=title, scales=scales,
                                     aspect=3.2)

            self.plots = {
                # log10 on a linear axis: viser 1.1.1's uPlot log axis (distr 3) drew nothing, in the live console
                # and in replay alike (seen in Chromium screenshots).
                "kappa": plot("log₁₀ κ, conditioning (κ in m²/rad²)", (("log₁₀ κ", "#d62728"),)),
                "V": plot("V = φ of the running controller", (("V", "#1f77b4"),)),
                "speed": plot("speed (m/s)", (("base", "#f58214"), ("command", "#7f7f7f"))),
                "error": plot("triangulation error (m, simulation)", (("error", "#9467bd"),)),
                "rates": plot("loop rates (Hz)", (("control", "#2ca02c"), ("sense", "#17becf"), ("plan", "#bcbd22"),
                                                  ("physics", "#8c564b"))),
            }
        with gui.add_folder("Event log", order=50):
            self.event_view = gui.add_html(events_html([]))
        self._events_shown: tuple[str, ...] = ()

    def _build_estop(self) -> None:
        gui = self.server.gui
        self.estop = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=0,
                                    hint="stops the robot within one control cycle; Reset E-STOP re-arms")
        self.gate.declare(self.estop, Role.ESTOP)

        async def estop(event: Any) -> None:
            # On the event loop, not the callback pool, and straight into the latch: nothing queued ahead of it can
            # delay the stop. Every client, with or without the token, may stop the robot.
            self.session.estop(f"tab {event.client_id}")

        self.estop.on_click(estop)
        gui.add_html(KEYBOARD_ESTOP_HTML, order=0.5)

    def _build_scene(self) -> None:
        """Nodes shared by every tab, for the current scene (called again after a scene load)."""
        scene, sc = self.scene, self.server.scene
        g = scene.grid
        xmin, xmax, ymin, ymax = g.extent
        self.painter = GroundPainter(scene)
        self.trails = {k: Trail() for k in ("robot", "estimate", "truth")}
        self.history.clear()
        self._map_version = -1
        self._occupied_drawn: np.ndarray | None = None
        size = max(xmax - xmin, ymax - ymin)
        cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
        cam = self.server.initial_camera
        # From above and a little south, aimed right of centre so the room sits clear of the control panel.
        cam.look_at = (cx + 0.14 * size, cy - 0.03 * size, 0.0)
        cam.position = (cx + 0.14 * size, cy - 0.34 * size, 0.86 * size)
        cam.up = (0.0, 0.0, 1.0)
        border = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]])
        sc.add_line_segments("/world/border", polyline_segments(border, 0.005), (60, 60, 68), thickness=3.0,
                             thickness_units="screen")
        team = len(scene.cameras) + len(scene.robots) > 2
        cpos = scene.camera.position
        sc.add_cylinder("/world/camera", radius=0.1, height=scene.camera.height, color=CAMERA,
                        position=(cpos[0], cpos[1], scene.camera.height / 2.0))
        sc.add_label("/world/camera_label", scene.camera.name if team else "stationary camera",
                     position=(cpos[0], cpos[1], scene.camera.height + 0.15))
        # The other observers of a team scene: under /team, removed whole when another scene is loaded.
        sc.remove_by_name("/team")
        for other in scene.extra_cameras:
            x, y = other.position
            sc.add_cylinder(f"/team/cameras/{other.name}", radius=0.1, height=other.height, color=CAMERA,
                            position=(x, y, other.height / 2.0))
            sc.add_label(f"/team/cameras/{other.name}/label", other.name,
                         position=(0.0, 0.0, other.height / 2.0 + 0.15))
        self.team_frames: dict[str, Any] = {}
        for spec in scene.extra_robots:
            frame = sc.add_frame(f"/team/robots/{spec.name}", show_axes=False,
                                 position=(spec.start[0], spec.start[1], 0.0), wxyz=_yaw_wxyz(spec.yaw))
            self._add_robot_body(f"/team/robots/{spec.name}", spec, spec.name)
            self.team_frames[spec.name] = frame
        r = scene.robot
        self.robot_frame = sc.add_frame("/robot", show_axes=False, position=(r.start[0], r.start[1], 0.0),
                                        wxyz=_yaw_wxyz(r.yaw))
        self._add_robot_body("/robot", r, r.name if team else None)
        self.estimate_node = sc.add_icosphere("/target/estimate", radius=0.16, color=TARGET, position=(0, 0, 0.3),
                                              visible=False)
        self.truth_node = sc.add_line_segments(
            "/target/truth", circle_segments((0.0, 0.0), scene.subject.radius, 0.02), TRUTH, thickness=3.0,
            thickness_units="screen", visible=self.source.simulated,
        )
        # The nodes that change every tick are added once, here, and then updated through their handles: viser
        # sends only the changed property (nothing when it is unchanged) instead of a whole new node per tick.
        self.ray_node = sc.add_line_segments(
            "/target/rays", np.zeros((2, 2, 3), np.float32), np.array([[CAMERA, CAMERA], [ROBOT, ROBOT]], np.uint8),
            thickness=1.5, thickness_units="screen", visible=False,
        )
        self.covariance_node = sc.add_line_segments(
            "/target/covariance", ellipse_segments((0.0, 0.0), ((0.0, 0.0), (0.0, 0.0)), 2.0, 0.02), TARGET,
            thickness=1.5, thickness_units="screen", visible=False,
        )
        self.velocity_node = sc.add_line_segments(
            "/robot_velocity", np.zeros((1, 2, 3), np.float32), VELOCITY, thickness=4.0, thickness_units="screen",
            visible=False,
        )
        self.trail_nodes = {
            name: sc.add_line_segments(f"/trails/{name}", np.zeros((0, 2, 3), np.float32), colour,
                                       thickness=1.5 if name == "truth" else 2.0, thickness_units="screen")
            for name, colour in (("robot", ROBOT), ("estimate", TARGET), ("truth", TRUTH))
        }
        self._redraw = True

    def _add_robot_body(self, frame: str, spec: RobotSpec, label: str | None) -> None:
        """A robot's body, heading and configuration-space disc under ``frame`` (and its name, in a team)."""
        sc = self.server.scene
        length, width = spec.footprint
        sc.add_box(f"{frame}/body", dimensions=(length, width, 0.25), color=ROBOT, position=(0.0, 0.0, 0.125))
        sc.add_line_segments(f"{frame}/heading", np.array([[[0.0, 0.0, 0.27], [length / 2 + 0.3, 0.0, 0.27]]]),
                             (120, 50, 0), thickness=4.0, thickness_units="screen")
        sc.add_line_segments(f"{frame}/cspace", circle_segments((0.0, 0.0), spec.radius, 0.01), ROBOT,
                             thickness=1.5, thickness_units="screen")
        if label is not None:
            sc.add_label(f"{frame}/label", label, position=(0.0, 0.0, 0.5))

    # ---- client lifecycle (viser threads: queue only)

    def queue(self, action: Callable[[], object]) -> bool:
        """Queue a UI action for the updater thread (any thread); False (dropped) when the queue is full."""
        try:
            self.actions.put_nowait(action)
            return True
        except queue.Full:
            return False

    def _refused(self, client_id: int | None, why: str) -> None:
        """The gate refused something (viser's event loop): into the event log, never back to the sender in bulk."""
        self.source.refused(f"tab {client_id}" if client_id is not None else "connection", why)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.queue(lambda: self._add_panel(client))

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        # A tab that goes away never stops the runtime; its hand drive, if any, ends by the deadman. Its panel must
        # go even if the action queue is full, so this one is not dropped.
        self.actions.put(lambda: self._remove_panel(client.client_id))

    def _add_panel(self, client: viser.ClientHandle) -> None:
        snap = self.source.snapshot
        settings = snap.settings if snap is not None else self.scene.planner
        self.panels[client.client_id] = ClientPanel(self, client, settings, controls=self.controls)
        self._redraw = True

    def _remove_panel(self, client_id: int) -> None:
        panel = self.panels.pop(client_id, None)
        if panel is not None:
            self.gate.forget(panel.declared)
        self.access.forget(client_id)

    def _on_click(self, event: viser.SceneClickEvent) -> None:
        if not self.access.allowed(event.client_id):
            return
        self.queue(lambda: self._apply_click(event.client_id, event.ray_origin, event.ray_direction))

    def _on_rect_select(self, event: viser.SceneRectSelectEvent) -> None:
        """A shift-drag on the 3-D view. The camera is read now, as it was for the gesture (viser locks the camera
        while a rect-select is dragged); the edit itself is made on the updater thread."""
        if not self.access.allowed(event.client_id):
            self.queue(lambda: self._refuse(event.client_id))
            return
        cam = event.client.camera
        view = (tuple(cam.position), tuple(cam.wxyz), float(cam.fov), float(cam.aspect))
        self.queue(lambda: self._apply_rect(event.client_id, view, event.screen_min, event.screen_max))

    # ---- UI actions (updater thread)

    def request_redraw(self) -> None:
        self._redraw = True

    def _apply_click(self, client_id: int, origin: tuple, direction: tuple) -> None:
        """Turn a floor click into an edit for the clicking tab's tool (cells at once, rectangles on 2nd corner)."""
        panel = self.panels.get(client_id)
        snap = self.session.snapshot
        if panel is None or panel.tool == "off" or snap is None:
            return
        occupied = snap.occupied
        cell = None
        top = ray_to_ground((origin[0], origin[1], origin[2] - OBSTACLE_HEIGHT), direction)
        if top is not None:
            c = self.painter.cell_at(top)
            if c is not None and occupied[c[1], c[0]]:
                cell = c
        if cell is None:
            p = ray_to_ground(origin, direction)
            cell = self.painter.cell_at(p) if p is not None else None
        if cell is None:
            return
        adding = panel.tool.startswith("add")
        if panel.tool.endswith("cell"):
            self._edit(panel, (cell,), adding, snap)
        elif panel.corner is None:
            panel.corner = cell
            panel.client.add_notification("Rectangle", f"corner {cell}; click the opposite corner",
                                          auto_close_seconds=3.0)
        else:
            changed = self._edit(panel, rectangle_cells(panel.corner, cell), adding, snap)
            panel.client.add_notification(
                "Rectangle", f"{'added' if adding else 'cleared'} {changed} cells from {panel.corner} to {cell}",
                auto_close_seconds=3.0, color="green",
            )
            panel.corner = None
        self._redraw = True

    def _edit(self, panel: ClientPanel, cells: tuple[tuple[int, int], ...], adding: bool, snap: Snapshot) -> int:
        """Submit the cells of ``cells`` that this edit really changes, and remember them for the tab's Undo."""
        occupied = snap.occupied
        changed = tuple(c for c in cells if bool(occupied[c[1], c[0]]) != adding)
        if changed:
            self.session.submit(EditCells(changed, adding), f"tab {panel.client_id}")
            panel.undo.append(EditCells(changed, adding))
        return len(changed)

    def undo_edit(self, panel: ClientPanel) -> None:
        """Undo the tab's last map edit (its cells flipped back); says so when there is nothing to undo."""
        if not panel.undo:
            panel.client.add_notification("Undo", "No map edit of this tab to undo.", auto_close_seconds=3.0,
                                          color="gray")
            return
        last = panel.undo.pop()
        self.session.submit(EditCells(last.cells, not last.occupied), f"tab {panel.client_id} (undo)")
        panel.client.add_notification("Undo", f"{'removed' if last.occupied else 'restored'} {len(last.cells)} cells",
                                      auto_close_seconds=3.0)
        self._redraw = True

    def _refuse(self, client_id: int) -> None:
        panel = self.panels.get(client_id)
        if panel is not None:
            panel._refuse()

    def _apply_rect(self, client_id: int, view: CameraView, screen_min: tuple[float, float],
                    screen_max: tuple[float, float]) -> None:
        """Turn a shift-drag box into one edit: the cells whose centres lie inside the box's footprint on the floor
        (its four corners cast onto z = 0 with the tab's camera), added or removed by the Map tab's tool."""
        panel = self.panels.get(client_id)
        if panel is None:
            return
        if panel.tool == "off":
            panel.client.add_notification("Map edit", "Choose an add or remove tool in the Map tab, then shift-drag.",
                                          auto_close_seconds=4.0, color="gray")
            return
        quad = screen_rect_to_ground(*view, screen_min, screen_max)
        if quad is None:
            panel.client.add_notification("Map edit", "Part of the box is above the horizon: drag over the floor.",
                                          auto_close_seconds=4.0, color="gray")
            return
        cells = quad_cells(self.scene.grid, quad)
        snap = self.session.snapshot
        if not cells or snap is None:
            return
        self._edit(panel, cells, panel.tool.startswith("add"), snap)
        self._redraw = True

    def save_scene(self, client: Any, file_name: str) -> Path | None:
        """Save the edited map (``Session.save_scene``) and tell the tab that asked."""
        outcome = self.session.save_scene(file_name, f"tab {getattr(client, 'client_id', '?')}")
        if outcome.ok:
            client.add_notification("Scene saved", outcome.message, color="yellow" if outcome.warning else "green",
                                    auto_close_seconds=10.0 if outcome.warning else 6.0)
        else:
            client.add_notification("Not saved", outcome.message, color="red", auto_close_seconds=8.0)
        return outcome.path

    def load_scene(self, client: Any | None, name_or_path: str) -> bool:
        """Replace the running scene (``Session.load_scene``); a bad file changes nothing and tells the tab."""
        who = f"tab {client.client_id}" if client is not None else "console"
        outcome = self.session.load_scene(name_or_path, who)
        if not outcome.ok:
            if client is not None:
                client.add_notification("Scene not loaded", outcome.message, color="red", auto_close_seconds=8.0)
            return False
        self._build_scene()
        for panel in self.panels.values():
            panel.ground = None
            panel.corner = None
            panel.undo.clear()  # edits of another map
        if client is not None:
            client.add_notification("Scene loaded", outcome.message, color="green", auto_close_seconds=4.0)
        return True

    # ---- updater thread

    def start(self) -> None:
        self.source.start()
        self._thread = threading.Thread(target=self._loop, name="viewpoint-console", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        try:
            self.source.stop()
        finally:
            self.server.stop()

    def _drain(self) -> None:
        while True:
            try:
                action = self.actions.get_nowait()
            except queue.Empty:
                return
            try:
                action()
            except Exception as exc:  # one bad action must not stop the console's updates
                log.error("console action failed: %s: %s", type(exc).__name__, exc)

    def _loop(self) -> None:
        period = 1.0 / POSE_HZ
        next_t = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            now = time.monotonic()
            self._drain()
            try:
                self._tell_recording_stopped()
                if self.on_tick is not None:
                    self.on_tick()
                snap = self.source.snapshot
                if snap is not None:
                    self._push_poses(snap)
                    self.rates["poses"].tick(now)
                    if tick % STATUS_EVERY == 0:
                        self._push_status(snap)
                        self.rates["status"].tick(now)
                    if self._redraw or tick % FIELD_EVERY == 0:
                        self._redraw = False
                        self._push_fields(snap)
                        self.rates["fields"].tick(now)
            except Exception as exc:  # viser hiccups (a client leaving mid-send) must not end the updates
                log.error("console update failed: %s: %s", type(exc).__name__, exc)
            tick += 1
            next_t += period
            if next_t < time.monotonic():
                next_t = time.monotonic() + period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _tell_recording_stopped(self) -> None:
        """Once per early stop of the recording (size cap, disk), a notification to every tab (it is in the event
        log already)."""
        session = self._session
        reason = session.recording_stopped if session is not None else None
        if reason is None or reason == self._told_recording_stop:
            return
        self._told_recording_stop = reason
        for panel in list(self.panels.values()):
            panel.client.add_notification("Recording stopped", f"{reason}; the run goes on unrecorded",
                                          color="red", auto_close_seconds=20.0)

    def _push_poses(self, snap: Snapshot) -> None:
        if snap.pose is not None:
            self.robot_frame.position = (snap.pose.x, snap.pose.y, 0.0)
            self.robot_frame.wxyz = _yaw_wxyz(snap.pose.yaw)
        for robot in snap.robots[1:]:
            frame = self.team_frames.get(robot.name)
            if frame is not None and robot.pose is not None:
                frame.position = (robot.pose.x, robot.pose.y, 0.0)
                frame.wxyz = _yaw_wxyz(robot.pose.yaw)
        est = snap.estimate
        has_fix = est is not None and est.position is not None
        if has_fix:
            assert est is not None and est.position is not None
            self.estimate_node.position = (est.position[0], est.position[1], 0.3)
            self.estimate_node.color = TARGET if est.ok else (150, 150, 150)
        self.estimate_node.visible = has_fix
        if snap.truth_subject is not None:
            self.truth_node.position = (snap.truth_subject[0], snap.truth_subject[1], 0.0)
        self._add_trails(snap)
        rays = observer_rays(snap, self.scene) if est is not None and est.ok and est.position is not None else None
        if rays is not None:
            self.ray_node.points, self.ray_node.colors = rays
        self.ray_node.visible = rays is not None
        # The tracking filter's 2-sigma position ellipse: how far to trust the estimate (it grows while coasting).
        ellipse_shown = est is not None and est.position is not None and est.covariance is not None
        if ellipse_shown:
            assert est is not None and est.position is not None and est.covariance is not None
            self.covariance_node.points = ellipse_segments(est.position, est.covariance, 2.0, 0.02)
        self.covariance_node.visible = ellipse_shown
        arrow_shown = snap.pose is not None and snap.decision is not None
        if arrow_shown:
            assert snap.pose is not None and snap.decision is not None
            vx, vy = snap.decision.velocity
            p = (snap.pose.x, snap.pose.y, 0.32)
            self.velocity_node.points = np.array([[p, (p[0] + 1.5 * vx, p[1] + 1.5 * vy, 0.32)]], np.float32)
        self.velocity_node.visible = arrow_shown

    def _push_status(self, snap: Snapshot) -> None:
        stats = self.source.stats()
        self.status.content = status_html(snap, stats, self.source.notes, scene_name=self.scene.name)
        self.observers_view.content = observers_html(snap)
        recent = self.source.events.recent(EVENTS_SHOWN)
        key = tuple(e["t"] for e in recent)
        if key != self._events_shown:
            self._events_shown = key
            self.event_view.content = events_html(recent)
        self._add_history(snap, stats)
        h = self.history
        self.plots["kappa"].data = h.data("kappa")
        self.plots["V"].data = h.data("V")
        self.plots["speed"].data = h.data("speed", "cmd")
        self.plots["error"].data = h.data("error")
        self.plots["rates"].data = h.data("control", "sense", "plan", "physics")
        for panel in list(self.panels.values()):
            panel.sync(snap.settings)

    def _add_history(self, snap: Snapshot, stats: dict[str, LoopStats]) -> None:
        est = snap.estimate
        err = None
        if snap.truth_subject is not None and est is not None and est.ok and est.position is not None:
            err = math.dist(est.position, snap.truth_subject)
        self.history.add(
            snap.stamp,
            kappa=_log10(est.kappa) if est is not None and est.ok else None,
            V=snap.decision.lyapunov if snap.decision is not None else None,
            speed=snap.true_speed if snap.true_speed is not None else abs(snap.command.v),
            cmd=abs(snap.command.v),
            error=err,
            **{k: s.hz for k, s in stats.items()},
        )

    def _add_trails(self, snap: Snapshot) -> None:
        if snap.pose is not None:
            self.trails["robot"].add((snap.pose.x, snap.pose.y))
        est = snap.estimate
        if est is not None and est.ok and est.position is not None:
            self.trails["estimate"].add(est.position)
        if snap.truth_subject is not None:
            self.trails["truth"].add(snap.truth_subject)

    def rewind(self, before: Sequence[Snapshot]) -> None:
        """Make the trails and plots what they would be after watching ``before`` (time order; the updater
        thread, as a queued action): a replay calls it on every seek, so a jump shows the past as it was live."""
        for trail in self.trails.values():
            trail.clear()
        self.history.clear()
        for i, snap in enumerate(before):
            self._add_trails(snap)
            if i % STATUS_EVERY == 0:
                self._add_history(snap, {})
        self._redraw = True

    def _push_fields(self, snap: Snapshot) -> None:
        occupied = snap.occupied
        if snap.map_version != self._map_version or occupied is not self._occupied_drawn:
            self._map_version, self._occupied_drawn = snap.map_version, occupied
            verts, faces = obstacle_mesh(occupied, self.scene.grid, OBSTACLE_HEIGHT)
            if len(faces):
                self.server.scene.add_mesh_simple("/world/obstacles", verts, faces, color=OBSTACLE,
                                                  flat_shading=True)
            else:
                self.server.scene.remove_by_name("/world/obstacles")
        for name, trail in self.trails.items():
            self.trail_nodes[name].points = polyline_segments(trail.array(), 0.015)
        self._push_ground(snap, occupied)
        self._push_cameras()

    def _push_ground(self, snap: Snapshot, occupied: np.ndarray) -> None:
        """Each tab's ground image, composed once per distinct layer choice."""
        g = self.scene.grid
        xmin, xmax, ymin, ymax = g.extent
        running = snap.decision.running if snap.decision is not None else ""
        images: dict[LayerConfig, np.ndarray] = {}
        for panel in list(self.panels.values()):
            img = images.get(panel.layers)
            if img is None:
                img = images[panel.layers] = self.painter.compose(occupied, snap.plan, panel.layers, running)
            bar = colour_bar_html(snap.plan, panel.layers.field, running)
            if bar != panel.colour_bar_shown:
                panel.colour_bar_shown = panel.colour_bar.content = bar
            if panel.ground is None:
                panel.ground = panel.client.scene.add_image(
                    "/ground", img, render_width=xmax - xmin, render_height=ymax - ymin, format="jpeg",
                    jpeg_quality=85, position=((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0), cast_shadow=False,
                    receive_shadow=False,
                )
            else:
                panel.ground.image = img

    def _push_cameras(self) -> None:
        images = self.source.camera_images(CAMERA_VIEW_WIDTH)
        if images is None:
            text = "_No camera views: the console is using simulated bearings (no images)._"
            if self.camera_note.content != text:
                self.camera_note.content = text
            return
        for name, img in images.items():
            handle = self.camera_images.get(name)
            if handle is None:
                with self.camera_folder:
                    handle = self.server.gui.add_image(img, label=name, format="jpeg", jpeg_quality=70)
                self.camera_images[name] = handle
            else:
                handle.image = img
        if self.camera_note.content:
            self.camera_note.content = ""


#: A ray's colour stands for its observer's share: from this grey (none) to the observer's colour (the largest).
RAY_NO_SHARE = np.array((200, 200, 205), dtype=np.float64)


def observer_rays(snap: Snapshot, scene: Scene) -> tuple[np.ndarray, np.ndarray] | None:
    """The bearing rays of ``snap``'s observers to its estimate: points float32 (n, 2, 3) and colours uint8 (n, 2, 3),
    each observer's colour (``OBSERVER_COLOURS``) faded to grey as its share of the information falls below the
    largest share; None when there is no estimate or no ray. A recording made before ``Snapshot.observers`` draws
    the first camera's and the robot's, as it did live."""
    est = snap.estimate
    if est is None or est.position is None:
        return None
    tx, ty = est.position
    if snap.observers:
        drawn = [(o.position, o.kind, o.share) for o in snap.observers if o.bearing is not None and o.position]
    else:
        drawn = [(scene.camera.position, ObserverKind.CAMERA, None)]
        drawn += [] if snap.pose is None else [((snap.pose.x, snap.pose.y), ObserverKind.ROBOT, None)]
    if not drawn:
        return None
    top = max((share for _, _, share in drawn if share is not None), default=0.0)
    points, colours = [], []
    for (x, y), kind, share in drawn:
        z = 0.6 if kind is ObserverKind.CAMERA else 0.3
        points.append([[x, y, z], [tx, ty, 0.3]])
        full = np.array(tuple(int(OBSERVER_COLOURS[kind][i:i + 2], 16) for i in (1, 3, 5)), dtype=np.float64)
        weight = 1.0 if share is None or top <= 0.0 else share / top
        colour = np.round(RAY_NO_SHARE + weight * (full - RAY_NO_SHARE)).astype(np.uint8)
        colours.append([colour, colour])
    return np.array(points, np.float32), np.array(colours, np.uint8)


def _log10(value: float | None) -> float | None:
    """log10 of a positive value, None for anything else (no fix, NaN, 0)."""
    return math.log10(value) if value is not None and value > 0 and math.isfinite(value) else None


def setup_factory(args: Any) -> tuple[Scene, Callable[[Scene], Setup]]:
    """The scene ``viewpoint console`` opens with and the set-up factory of its flags (``--rig``, ``--robot``,
    ``--observations``, ``--zenoh`` and the session flags): what every scene the operator loads is built with."""
    from app.net.nodes import zenoh_options
    from app.setup import SetupOptions, build_setup
    from core.rig import load_rig

    # A rig names the map it runs in; the console draws that one.
    scene = load_rig(args.rig).run_scene() if args.rig else read_scene(args.scene)
    options = SetupOptions.parse(args.robot, args.observations, rig=args.rig, net=zenoh_options(args),
                                 net_wait_s=getattr(args, "zenoh_wait", 5.0))

    def make_setup(s: Scene) -> Setup:
        return build_setup(s, options)

    return scene, make_setup


def serve(args: Any) -> int:
    """``viewpoint console``: serve the console for ``args.scene`` until interrupted."""
    scene, make_setup = setup_factory(args)
    record = RecordSpec.from_args(args)
    console = Console(scene, make_setup, host=args.host, port=args.port, allowed_hosts=tuple(args.allow_host),
                      allowed_origins=tuple(args.allow_origin), record=record)

    def announce() -> None:
        print(f"viewpoint console: {console.url}  (scene {scene.name})", flush=True)
        print(f"viewpoint console: event log {console.session.events.path}", flush=True)
        if record.enabled:
            print(f"viewpoint console: recording to {console.session.dir}", flush=True)
        if console.access.required:
            print(f"viewpoint console: bound to {args.host}; controls need the token: {console.access.token}",
                  flush=True)
            print("viewpoint console: warning: off loopback this is plain HTTP: the token and everything shown cross "
                  "the network unencrypted; put it behind a TLS reverse proxy (README, Security)", flush=True)
        for note in console.session.notes:
            print(f"viewpoint console: note: {note}", flush=True)

    return serve_until_interrupted(console, announce)


def serve_until_interrupted(console: Console, announce: Callable[[], None]) -> int:
    """Start ``console``, ``announce`` it (what to print), and serve until Ctrl-C; then stop it. A Ctrl-C at any
    moment after the start, the announcement included, still stops it cleanly. The exit status (0)."""
    console.start()
    try:
        announce()
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        console.stop()
    return 0


def check_bindable(host: str, port: int, timeout_s: float = 3.0) -> None:
    """Raise a one-line ``ViewpointError`` unless ``(host, port)`` can be bound now (port 0: any free port).

    viser would try the next 1000 ports on failure (and hang when none binds, e.g. an address of another machine),
    so the console checks first: a bad port or host is an error within ``timeout_s``, never a silent move.
    """
    if not 0 <= port <= 65535:
        raise ViewpointError(f"--port {port}: must be in 0..65535 (0: any free port)")
    resolved: list[Any] = []

    def resolve() -> None:
        try:
            resolved.extend(socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE))
        except (socket.gaierror, UnicodeError, ValueError) as exc:
            resolved.append(exc)

    worker = threading.Thread(target=resolve, daemon=True)
    worker.start()
    worker.join(timeout_s)
    if not resolved:
        raise ViewpointError(f"--host {host}: name lookup did not finish within {timeout_s:g} s")
    if isinstance(resolved[0], Exception):
        raise ViewpointError(f"--host {host}: cannot resolve: {resolved[0]}")
    family, kind, proto, _, address = resolved[0]
    with socket.socket(family, kind, proto) as probe:
        # The same option asyncio's server sets, so a port in TIME_WAIT is not reported busy.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            what = "in use (is another console running?)" if exc.errno == errno.EADDRINUSE else exc.strerror
            raise ViewpointError(f"--host {host} --port {port}: cannot bind: {what}") from None
