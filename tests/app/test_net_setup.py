"""``--zenoh`` set-ups (app/net/remote.py through app/setup.py): what an operator gets wrong is one line."""

from __future__ import annotations

import subprocess
import sys

import pytest
from zenoh_support import KEY, ROOT, free_port, options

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
