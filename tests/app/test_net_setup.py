"""``--zenoh`` set-ups (app/net/remote.py through app/setup.py): what an operator gets wrong is one line."""

from __future__ import annotations

import subprocess
import sys

import pytest
from support import wait_for
from zenoh_support import KEY, ROOT, free_port, node, options, stop

from app.net.envelope import KEY_ENV
from app.setup import SetupOptions, build_setup
from core.errors import ViewpointError
from core.scene import load_scene

pytest.importorskip("zenoh")


@pytest.mark.wallclock
def test_no_robot_node_is_one_error_line_after_the_wait() -> None:
    with pytest.raises(ViewpointError, match=r"no robot node 'robot' heard on site lab within 0.3 s"):
        build_setup(load_scene("paper_room"), SetupOptions.parse(net=options(free_port()), net_wait_s=0.3))


def test_remote_observations_need_zenoh() -> None:
    with pytest.raises(ViewpointError, match="give --zenoh"):
        build_setup(load_scene("paper_room"), SetupOptions.parse(observations="remote"))


@pytest.mark.parametrize(("flags", "error"), [
    (["--site", "a/b"], "--site: 'a/b' is not a name"),
    (["--listen", "tcp/10.1.2.3:7447", "--loopback-only"], "not a loopback address"),
    (["--listen", "udp/127.0.0.1:7447"], "expected tcp/HOST:PORT"),
    (["--zenoh-wait", "nan"], "zenoh-wait"),
])
def test_bad_zenoh_flags_are_one_line(flags: list[str], error: str) -> None:
    env = {"PYTHONPATH": str(ROOT), KEY_ENV: KEY.secret.decode(), "PATH": "/usr/bin:/bin"}
    result = subprocess.run([sys.executable, "-m", "app.cli", "headless", "--zenoh", "--duration", "1", *flags],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if not line.startswith("viewpoint: --zenoh: on the wall")]
    assert len(lines) == 1 and error in lines[0], result.stderr


def test_a_missing_key_is_one_line() -> None:
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    result = subprocess.run([sys.executable, "-m", "app.cli", "node", "camera", "--name", "stationary"], cwd=ROOT,
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "give --key-file" in result.stderr


@pytest.mark.wallclock
def test_set_ups_on_the_same_options_share_one_bus_until_the_last_closes() -> None:
    """The console builds a loaded scene's set-up before stopping the old one: both must open on one endpoint."""
    from app.net import remote

    port = free_port()
    robot_port = free_port()
    process = node("robot", "robot", robot_port, (port,), "--sim-epoch", "0")
    try:
        opts = SetupOptions.parse(net=options(port), net_wait_s=30.0)
        first = build_setup(load_scene("paper_room"), opts)
        second = build_setup(load_scene("paper_room"), opts)  # a second listener on the port would fail here
        assert first.robot.bus is second.robot.bus  # type: ignore[attr-defined]
        first.close()
        assert wait_for(lambda: second.robot.status().link_ok and second.robot.pose() is not None, 5.0)
        second.close()
        assert opts.net not in remote._buses
        third = build_setup(load_scene("paper_room"), opts)  # the endpoint is free again
        third.close()
    finally:
        stop(process)


@pytest.mark.wallclock
def test_the_console_serves_on_a_site_s_nodes() -> None:
    """``viewpoint console --zenoh``: the page is served and the start-up notes name the nodes it found."""
    import os
    import re
    import urllib.request

    port, robot_port = free_port(), free_port()
    robot = node("robot", "robot", robot_port, (port,), "--sim-epoch", "0")
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{KEY_ENV: KEY.secret.decode()})
    console = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "console", "--port", "0", "--no-record", "--zenoh", "--zenoh-wait", "30",
         "--loopback-only", "--listen", f"tcp/127.0.0.1:{port}"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        assert console.stdout is not None
        for line in console.stdout:
            lines.append(line)
            if "note: zenoh site" in line:
                break
        url = re.search(r"(http://\S+)", "".join(lines))
        assert url, "".join(lines)
        assert "robot node robot" in lines[-1] and "camera nodes stationary not heard yet" in lines[-1]
        with urllib.request.urlopen(url.group(1), timeout=30) as response:
            assert response.status == 200
    finally:
        err = stop(console)
        stop(robot)
    assert "Traceback" not in err, err
