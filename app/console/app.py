"""The viser operator console: a shared 3D view of the room, a status block, telemetry, and per-tab controls.

Threads: viser's own (event loop and callback pool), the runtime's stage threads, and one updater thread here. viser
callbacks only queue (operator commands to the runtime, UI actions to ``Console.actions``). The updater is the one
writer of everything the console shows and of the per-tab panel state: it drains the action queue and pushes the
latest snapshot to viser at ``POSE_HZ`` (poses, rays), every ``STATUS_EVERY``-th tick (status, plots) and every
``FIELD_EVERY``-th tick or on an edit (ground images, trails, camera views). It never opens ``server.atomic()``: image encoding happens in the setters, and an
atomic block would hold every client's messages while it ran.
"""

from __future__ import annotations

import math
import queue
import socket
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

import numpy as np
import viser
import viser.uplot as uplot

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
    draw_camera_view,
    obstacle_mesh,
    polyline_segments,
    quad_cells,
    ray_to_ground,
    rectangle_cells,
    screen_rect_to_ground,
)
from app.console.panel import ClientPanel
from app.console.scenefile import save_path, scene_to_toml
from app.console.security import Access, refuse_share_tunnel
from app.console.status import status_html
from app.pipeline import EditCells, EStop, Snapshot
from app.runtime import Runtime
from core.errors import ViewpointError
from core.scene import SCENES_DIR, Scene, parse_scene
from core.scene import load_scene as read_scene

POSE_HZ = 10.0
#: Status and plots every 2nd tick (5 Hz), ground images, trails and camera views every 3rd (3.3 Hz).
STATUS_EVERY = 2
FIELD_EVERY = 3
#: Obstacles are drawn as boxes this tall (m); clicks first try their tops so editing from an angle hits the cell seen.
OBSTACLE_HEIGHT = 0.3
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
    """Serves one runtime (replaced when the operator loads a scene) to any number of browser tabs.

    ``make_runtime(scene)`` builds a runtime for a scene with the command-line options (robot, observations), so a
    scene loaded from the console runs on the same set-up as the first.
    """

    def __init__(
        self,
        scene: Scene,
        make_runtime: Callable[[Scene], Runtime],
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
        save_dir: Path | None = None,
    ):
        self.make_runtime = make_runtime
        self.scene = scene
        self.runtime = make_runtime(scene)
        self.host = host
        self.access = Access(host, token)
        self.save_dir = save_dir if save_dir is not None else Path.cwd() / "runs" / "scenes"
        self.actions: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self.panels: dict[int, ClientPanel] = {}
        self.scene_names = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))
        self.rates = {k: RateCounter() for k in ("poses", "status", "fields")}
        self._stop = threading.Event()
        self._redraw = True
        self._thread: threading.Thread | None = None

        self.server = viser.ViserServer(host=host, port=port, label="viewpoint", verbose=False)
        refuse_share_tunnel(self.server)
        self.server.gui.configure_theme(
            show_share_button=False, show_logo=False, control_width="large", brand_color=ROBOT, dark_mode=False
        )
        self._build_shared_gui()
        self._build_scene()
        self.server.scene.on_click()(self._on_click)
        self.server.scene.on_rect_select(modifier="shift")(self._on_rect_select)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    # ---- identity

    @property
    def port(self) -> int:
        """The port really bound (viser silently moves to the next free one)."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        shown = socket.gethostname() if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{shown}:{self.port}"

    @property
    def scene_label(self) -> str:
        return self.scene.name if self.scene.name in self.scene_names else self.scene_names[0]

    # ---- construction (main thread, before any client)

    def _build_shared_gui(self) -> None:
        gui = self.server.gui
        self.estop = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=0,
                                    hint="stops the robot within one control cycle; Reset E-STOP re-arms")

        async def estop(event: Any) -> None:
            # On the event loop, not the callback pool: nothing queued ahead of it can delay the stop. Every client,
            # with or without the token, may stop the robot.
            self.runtime.submit(EStop())

        self.estop.on_click(estop)
        self.status = gui.add_html(status_html(None, {}), order=1)
        self.camera_folder = gui.add_folder("Camera views", order=60)
        with self.camera_folder:
            self.camera_note = gui.add_markdown("")
            self.camera_images: dict[str, Any] = {}
        with gui.add_folder("Telemetry", order=70):
            self.history = History(("kappa", "V", "speed", "cmd", "error", "control", "sense", "plan", "physics"))
            blank = (np.zeros(1), np.zeros(1))

            def plot(title: str, labels: tuple[tuple[str, str], ...], log: bool = False) -> Any:
                series = (uplot.Series(label="t (s)"),) + tuple(
                    uplot.Series(label=label, stroke=colour, width=2) for label, colour in labels
                )
                scales = {"x": uplot.Scale(time=False, auto=True)}
                if log:
                    scales["y"] = uplot.Scale(distr=3, log=10)
                return gui.add_uplot(blank + (np.zeros(1),) * (len(labels) - 1), series, title=title, scales=scales,
                                     aspect=3.2)

            self.plots = {
                "kappa": plot("κ conditioning (m²/rad²)", (("κ", "#d62728"),), log=True),
                "V": plot("V = φ of the running controller", (("V", "#1f77b4"),)),
                "speed": plot("speed (m/s)", (("base", "#f58214"), ("command", "#7f7f7f"))),
                "error": plot("triangulation error (m, simulation)", (("error", "#9467bd"),)),
                "rates": plot("loop rates (Hz)", (("control", "#2ca02c"), ("sense", "#17becf"), ("plan", "#bcbd22"),
                                                  ("physics", "#8c564b"))),
            }

    def _build_scene(self) -> None:
        """Nodes shared by every tab, for the current scene (called again after a scene load)."""
        scene, sc = self.scene, self.server.scene
        g = scene.grid
        xmin, xmax, ymin, ymax = g.extent
        self.painter = GroundPainter(scene)
        self.trails = {k: Trail() for k in ("robot", "estimate", "truth")}
        self.history.clear()
        self._occupied_key: bytes | None = None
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
        cpos = scene.camera.position
        sc.add_cylinder("/world/camera", radius=0.1, height=scene.camera.height, color=CAMERA,
                        position=(cpos[0], cpos[1], scene.camera.height / 2.0))
        sc.add_label("/world/camera_label", "stationary camera",
                     position=(cpos[0], cpos[1], scene.camera.height + 0.15))
        r = scene.robot
        self.robot_frame = sc.add_frame("/robot", show_axes=False, position=(r.start[0], r.start[1], 0.0),
                                        wxyz=_yaw_wxyz(r.yaw))
        length, width = r.footprint
        sc.add_box("/robot/body", dimensions=(length, width, 0.25), color=ROBOT, position=(0.0, 0.0, 0.125))
        sc.add_line_segments("/robot/heading", np.array([[[0.0, 0.0, 0.27], [length / 2 + 0.3, 0.0, 0.27]]]),
                             (120, 50, 0), thickness=4.0, thickness_units="screen")
        sc.add_line_segments("/robot/cspace", circle_segments((0.0, 0.0), r.radius, 0.01), ROBOT, thickness=1.5,
                             thickness_units="screen")
        self.estimate_node = sc.add_icosphere("/target/estimate", radius=0.16, color=TARGET, position=(0, 0, 0.3),
                                              visible=False)
        self.truth_node = sc.add_line_segments(
            "/target/truth", circle_segments((0.0, 0.0), scene.subject.radius, 0.02), TRUTH, thickness=3.0,
            thickness_units="screen", visible=self.runtime.setup.world is not None,
        )
        self._redraw = True

    # ---- client lifecycle (viser threads: queue only)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.actions.put(lambda: self._add_panel(client))

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        # A tab that goes away never stops the runtime; its hand drive, if any, ends by the deadman.
        self.actions.put(lambda: self._remove_panel(client.client_id))

    def _add_panel(self, client: viser.ClientHandle) -> None:
        snap = self.runtime.snapshot
        settings = snap.settings if snap is not None else self.scene.planner
        self.panels[client.client_id] = ClientPanel(self, client, settings)
        self._redraw = True

    def _remove_panel(self, client_id: int) -> None:
        self.panels.pop(client_id, None)
        self.access.forget(client_id)

    def _on_click(self, event: viser.SceneClickEvent) -> None:
        if not self.access.allowed(event.client_id):
            return
        self.actions.put(lambda: self._apply_click(event.client_id, event.ray_origin, event.ray_direction))

    def _on_rect_select(self, event: viser.SceneRectSelectEvent) -> None:
        """A shift-drag on the 3-D view. The camera is read now, as it was for the gesture (viser locks the camera
        while a rect-select is dragged); the edit itself is made on the updater thread."""
        if not self.access.allowed(event.client_id):
            self.actions.put(lambda: self._refuse(event.client_id))
            return
        cam = event.client.camera
        view = (tuple(cam.position), tuple(cam.wxyz), float(cam.fov), float(cam.aspect))
        self.actions.put(lambda: self._apply_rect(event.client_id, view, event.screen_min, event.screen_max))

    # ---- UI actions (updater thread)

    def request_redraw(self) -> None:
        self._redraw = True

    def _apply_click(self, client_id: int, origin: tuple, direction: tuple) -> None:
        """Turn a floor click into an edit for the clicking tab's tool (cells at once, rectangles on 2nd corner)."""
        panel = self.panels.get(client_id)
        if panel is None or panel.tool == "off":
            return
        occupied = self.runtime.pipeline.occupied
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
            self.runtime.submit(EditCells((cell,), adding))
        elif panel.corner is None:
            panel.corner = cell
            panel.client.add_notification("Rectangle", f"corner {cell}; click the opposite corner",
                                          auto_close_seconds=3.0)
        else:
            self.runtime.submit(EditCells(rectangle_cells(panel.corner, cell), adding))
            panel.corner = None
        self._redraw = True

    def _refuse(self, client_id: int) -> None:
        panel = self.panels.get(client_id)
        if panel is not None:
            panel._refuse()

    def _apply_rect(self, client_id: int, view: tuple, screen_min: tuple, screen_max: tuple) -> None:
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
        if not cells:
            return
        self.runtime.submit(EditCells(cells, panel.tool.startswith("add")))
        self._redraw = True

    def save_scene(self, client: viser.ClientHandle, file_name: str) -> Path | None:
        """Write the edited map and current settings as a scene file under ``save_dir``; it must load back."""
        try:
            path = save_path(self.save_dir, file_name)
            snap = self.runtime.snapshot
            settings = snap.settings if snap is not None else self.scene.planner
            text = scene_to_toml(self.scene, self.runtime.pipeline.occupied, settings, name=path.stem)
            parse_scene(text, source=path)  # refuse to write a file that would not load back
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        except (ViewpointError, OSError) as exc:
            client.add_notification("Not saved", str(exc).splitlines()[0], color="red", auto_close_seconds=8.0)
            return None
        client.add_notification("Scene saved", str(path), color="green", auto_close_seconds=6.0)
        return path

    def load_scene(self, client: viser.ClientHandle | None, name_or_path: str) -> bool:
        """Replace the running scene. A bad file changes nothing and gives a one-line notification."""
        try:
            scene = read_scene(name_or_path.strip())
            runtime = self.make_runtime(scene)
        except (ViewpointError, OSError) as exc:
            if client is not None:
                client.add_notification("Scene not loaded", str(exc).splitlines()[0], color="red",
                                        auto_close_seconds=8.0)
            return False
        old = self.runtime
        old.stop()
        self.scene, self.runtime = scene, runtime
        runtime.start()
        self._build_scene()
        for panel in self.panels.values():
            panel.ground = None
            panel.corner = None
        if client is not None:
            client.add_notification("Scene loaded", scene.name, color="green", auto_close_seconds=4.0)
        return True

    # ---- updater thread

    def start(self) -> None:
        self.runtime.start()
        self._thread = threading.Thread(target=self._loop, name="viewpoint-console", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self.runtime.stop()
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
                print(f"viewpoint: console action failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    def _loop(self) -> None:
        period = 1.0 / POSE_HZ
        next_t = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            now = time.monotonic()
            self._drain()
            snap = self.runtime.snapshot
            try:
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
                print(f"viewpoint: console update failed: {type(exc).__name__}: {exc}", file=sys.stderr)
            tick += 1
            next_t += period
            if next_t < time.monotonic():
                next_t = time.monotonic() + period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _push_poses(self, snap: Snapshot) -> None:
        if snap.pose is not None:
            self.robot_frame.position = (snap.pose.x, snap.pose.y, 0.0)
            self.robot_frame.wxyz = _yaw_wxyz(snap.pose.yaw)
            self.trails["robot"].add((snap.pose.x, snap.pose.y))
        est = snap.estimate
        has_fix = est is not None and est.position is not None
        if has_fix:
            assert est is not None and est.position is not None
            self.estimate_node.position = (est.position[0], est.position[1], 0.3)
            self.estimate_node.color = TARGET if est.ok else (150, 150, 150)
            if est.ok:
                self.trails["estimate"].add(est.position)
        self.estimate_node.visible = has_fix
        if snap.truth_subject is not None:
            self.truth_node.position = (snap.truth_subject[0], snap.truth_subject[1], 0.0)
            self.trails["truth"].add(snap.truth_subject)
        rays = []
        if has_fix and est is not None and est.ok and est.position is not None and snap.pose is not None:
            tx, ty = est.position
            cam = self.scene.camera.position
            rays = [[[cam[0], cam[1], 0.6], [tx, ty, 0.3]], [[snap.pose.x, snap.pose.y, 0.3], [tx, ty, 0.3]]]
        colours = np.array([[CAMERA, CAMERA], [ROBOT, ROBOT]], np.uint8)[: len(rays)]
        self.server.scene.add_line_segments(
            "/target/rays", np.asarray(rays, np.float32).reshape(-1, 2, 3), colours.reshape(-1, 2, 3),
            thickness=1.5, thickness_units="screen",
        )
        if snap.pose is not None and snap.decision is not None:
            vx, vy = snap.decision.velocity
            p = (snap.pose.x, snap.pose.y, 0.32)
            arrow = np.array([[p, (p[0] + 1.5 * vx, p[1] + 1.5 * vy, 0.32)]], np.float32)
            self.server.scene.add_line_segments("/robot_velocity", arrow, (24, 150, 60), thickness=4.0,
                                                thickness_units="screen")

    def _push_status(self, snap: Snapshot) -> None:
        stats = self.runtime.stats()
        notes = self.runtime.setup.notes
        self.status.content = status_html(snap, stats, notes, scene_name=self.scene.name)
        world = self.runtime.setup.world
        est = snap.estimate
        err = None
        if snap.truth_subject is not None and est is not None and est.ok and est.position is not None:
            err = math.dist(est.position, snap.truth_subject)
        self.history.add(
            snap.stamp,
            kappa=est.kappa if est is not None and est.ok else None,
            V=snap.decision.lyapunov if snap.decision is not None else None,
            speed=abs(world.v) if world is not None else abs(snap.command.v),
            cmd=abs(snap.command.v),
            error=err,
            **{k: s.hz for k, s in stats.items()},
        )
        h = self.history
        self.plots["kappa"].data = h.data("kappa")
        self.plots["V"].data = h.data("V")
        self.plots["speed"].data = h.data("speed", "cmd")
        self.plots["error"].data = h.data("error")
        self.plots["rates"].data = h.data("control", "sense", "plan", "physics")
        for panel in list(self.panels.values()):
            panel.sync(snap.settings)

    def _push_fields(self, snap: Snapshot) -> None:
        occupied = self.runtime.pipeline.occupied
        key = np.packbits(occupied).tobytes()
        if key != self._occupied_key:
            self._occupied_key = key
            verts, faces = obstacle_mesh(occupied, self.scene.grid, OBSTACLE_HEIGHT)
            if len(faces):
                self.server.scene.add_mesh_simple("/world/obstacles", verts, faces, color=OBSTACLE,
                                                  flat_shading=True)
            else:
                self.server.scene.remove_by_name("/world/obstacles")
        for name, trail in self.trails.items():
            colour = {"robot": ROBOT, "estimate": TARGET, "truth": TRUTH}[name]
            self.server.scene.add_line_segments(f"/trails/{name}", polyline_segments(trail.array(), 0.015), colour,
                                                thickness=1.5 if name == "truth" else 2.0, thickness_units="screen")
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
            if panel.ground is None:
                panel.ground = panel.client.scene.add_image(
                    "/ground", img, render_width=xmax - xmin, render_height=ymax - ymin, format="jpeg",
                    jpeg_quality=85, position=((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0), cast_shadow=False,
                    receive_shadow=False,
                )
            else:
                panel.ground.image = img

    def _push_cameras(self) -> None:
        vision = self.runtime.setup.vision
        if vision is None:
            text = "_No camera views: the console is using ideal bearings (no images)._"
            if self.camera_note.content != text:
                self.camera_note.content = text
            return
        for name, view in camera_views(vision).items():
            img = draw_camera_view(**view, width=CAMERA_VIEW_WIDTH)
            handle = self.camera_images.get(name)
            if handle is None:
                with self.camera_folder:
                    handle = self.server.gui.add_image(img, label=name, format="jpeg", jpeg_quality=70)
                self.camera_images[name] = handle
            else:
                handle.image = img
        if self.camera_note.content:
            self.camera_note.content = ""


def camera_views(vision: object) -> dict[str, dict[str, Any]]:
    """Per-camera frames and overlays from ``vision.status`` (an ``app.vision.VisionStatus``): name -> keyword
    arguments of ``draw_camera_view``. The detection box is drawn on the stationary view, the search area, best
    window and score map on the mobile one; cameras without a frame yet are left out."""
    status = getattr(vision, "status", None)
    if status is None:
        return {}
    out: dict[str, dict[str, Any]] = {}
    if status.stationary_frame is not None:
        out["stationary camera"] = {"frame": status.stationary_frame.image, "detection": status.detection}
    if status.mobile_frame is not None:
        out["robot camera"] = {
            "frame": status.mobile_frame.image,
            "search": status.search_area,
            "best": status.best_window,
            "score_map": status.score_map,
        }
    return out


def serve(args: Any) -> int:
    """``viewpoint console``: serve the console for ``args.scene`` until interrupted."""
    from app.runtime import build_setup
    from core.rig import load_rig

    # A rig names the map it runs in; the console draws that one.
    scene = load_rig(args.rig).run_scene() if args.rig else read_scene(args.scene)
    options = {"robot": args.robot, "rig": args.rig, "observations": args.observations}

    def make_runtime(s: Scene) -> Runtime:
        return Runtime(build_setup(s, **options))

    console = Console(scene, make_runtime, host=args.host, port=args.port)
    console.start()
    print(f"viewpoint console: {console.url}  (scene {scene.name})", flush=True)
    if console.access.required:
        print(f"viewpoint console: bound to {args.host}; controls need the token: {console.access.token}", flush=True)
    for note in console.runtime.setup.notes:
        print(f"viewpoint console: note: {note}", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        console.stop()
    return 0

