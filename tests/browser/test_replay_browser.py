"""``viewpoint replay`` in a real headless Chromium (Debian's ``/usr/bin/chromium`` driven by Playwright).

Shows: the replay console loads and draws the room; it has no control that acts on a robot (no E-STOP, no tracking,
teleop, map or settings control, no Run, Planner, Map or Drive tab); Play moves the robot along its recorded path;
typing a time into the timeline seeks there, with the recorded pose; Pause holds it; the camera views show the
recorded frames. Screenshots go to the test's tmp path (printed with -s). Skips cleanly without Playwright or
Chromium. WebGL renders in software here (2-7 FPS), so waits are generous.
"""

from __future__ import annotations

import numpy as np
import pytest
from support import console_browser_module

_base = console_browser_module()  # skips this module too when Playwright or Chromium is missing

from app.console import Console  # noqa: E402 (after the base module's skips)
from app.console.layers import draw_camera_view  # noqa: E402
from app.console.replay import ReplayControls, source_from_recording  # noqa: E402
from app.headless import run_headless  # noqa: E402
from app.recording.messages import heat_levels  # noqa: E402
from app.recording.reader import camera_frames, camera_overlays, open_recording  # noqa: E402
from app.recording.run import RecordSpec  # noqa: E402
from core.scene import load_scene  # noqa: E402

browser = _base.browser
wait_for = _base.wait_for
sync_api = _base.sync_api
#: Text of controls that would act on a robot: none may be on the page.
ROBOT_BUTTONS = ("E-STOP", "Start tracking", "Stop tracking", "Reset E-STOP", "Forward", "Turn left", "Turn right",
                 "Back", "Save scene file", "Load scene", "Undo last edit", "Unlock controls")
ROBOT_TABS = ("Run", "Planner", "Map", "Drive")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A recorded 25 s vision run of the paper room (camera views at 2 Hz), opened as a replay source."""
    directory = tmp_path_factory.mktemp("rec") / "run"
    run_headless(load_scene("paper_room"), duration=25.0, progress=False, observations="vision",
                 record=RecordSpec(path=directory, camera_hz=2.0))
    return directory


@pytest.fixture
def replay(recording):
    source = source_from_recording(open_recording(recording))
    console = Console(source.scene, None, port=0, source=source)
    controls = ReplayControls(console, source)
    console.on_tick = controls.sync
    console.start()
    yield console, source
    console.stop()


def _robot_x(page) -> float:
    return float(page.evaluate("() => window.__viserMutable.nodeRefFromName['/robot'].position.x"))


def test_replay_plays_seeks_and_pauses_without_any_robot_control(browser, recording, replay, tmp_path):
    console, source = replay
    page, _ = _base._open(browser, console)  # loaded: the room, the robot and the ground drawn, one panel
    sync_api.expect(page.get_by_text("Replay of ")).to_be_visible()
    for name in ROBOT_BUTTONS:
        assert page.get_by_role("button", name=name, exact=True).count() == 0, name
    for name in ROBOT_TABS:
        assert page.get_by_role("tab", name=name, exact=True).count() == 0, name
    assert page.get_by_role("tab", name="Layers").count() == 1
    start_x = snaps_x = source.timeline.snapshots[0].pose.x
    page.screenshot(path=str(tmp_path / "replay_start.png"))

    page.get_by_role("button", name="Play").click()
    assert wait_for(lambda: source.clock.position() - source.clock.start_s > 3.0, 20.0)
    # The browser's robot follows the recorded path (the paper room's robot starts at x = 4.35 m and moves).
    assert wait_for(lambda: abs(_robot_x(page) - start_x) > 0.05, 20.0)
    page.screenshot(path=str(tmp_path / "replay_playing.png"))

    page.get_by_role("button", name="Pause").click()
    assert wait_for(lambda: not source.clock.playing, 10.0)
    held = source.clock.position()

    # The slider's number box (typing there seeks; arrow keys on the slider would also orbit the 3-D camera).
    box = page.locator("xpath=//label[text()='Time (s)']/ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
                       "//input[contains(@class, 'NumberInput-input')]")
    box.fill("20")
    box.press("Enter")
    target = source.clock.start_s + 20.0
    assert wait_for(lambda: abs(source.clock.position() - target) < 1e-6, 20.0), (held, source.clock.position())
    pose = source.timeline.at(target).pose
    assert wait_for(lambda: abs(_robot_x(page) - pose.x) < 1e-3, 20.0), (_robot_x(page), pose.x, snaps_x)
    sync_api.expect(page.get_by_text("at 20.0 / 25.0 s")).to_be_visible()
    # Both recorded camera views are on the page, as the frames of that time.
    for name in ("stationary camera", "robot camera"):
        sync_api.expect(page.get_by_text(name, exact=True)).to_be_visible()
    # What the page is sent is the robot camera's last frame recorded by then, read here straight from the file, with
    # the overlays recorded beside it drawn as the live console drew them.
    rec = open_recording(recording)
    recorded = [(t, image) for t, name, image in camera_frames(rec) if name == "mobile"]
    t_frame, frame = max(((t, image) for t, image in recorded if t <= target), key=lambda item: item[0])
    o = {t: o for t, name, o in camera_overlays(rec) if name == "mobile"}[t_frame]
    expected = draw_camera_view(np.ascontiguousarray(frame[..., ::-1]), search=o.search, best=o.best,
                                score_map=None if o.score_map is None else heat_levels(o.score_map), width=480)
    assert wait_for(lambda: np.array_equal(console.camera_images["robot camera"].image, expected), 10.0)
    page.wait_for_timeout(1500)  # let the software renderer draw the ground and trails before the screenshot
    page.screenshot(path=str(tmp_path / "replay_seek.png"))
    page.mouse.move(1400, 700)  # over the control panel, which scrolls on its own
    page.mouse.wheel(0, 900)
    page.wait_for_timeout(800)
    page.screenshot(path=str(tmp_path / "replay_camera.png"))
    print(f"replay screenshots in {tmp_path}")
    page.close()
