"""One robot, one port: a second RflexRobot on a port that a driver holds (in this process or another, by the same
path or another path to the same device) is refused with a one-line LinkError naming the holder."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from core.errors import LinkError
from drivers.rflex.driver import RflexRobot
from drivers.rflex.portlock import PortLock, lock_path
from drivers.rflex.sim_base import SimRflexBase

REPO = Path(__file__).resolve().parents[2]

HOLDER = textwrap.dedent("""
    import sys
    from drivers.rflex.driver import RflexRobot
    robot = RflexRobot(sys.argv[1])
    print("ready", flush=True)
    sys.stdin.read()  # hold the port until the parent closes our stdin
    robot.close()
""")


@pytest.fixture
def base(tmp_path: Path):
    with SimRflexBase(link_path=tmp_path / "ttyRFLEX") as sim:
        yield sim


def open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


def test_a_second_driver_in_this_process_is_refused_until_the_first_closes(base) -> None:
    fds = open_fds()
    first = RflexRobot(base.path)
    try:
        with pytest.raises(LinkError) as info:
            RflexRobot(base.path)
        assert str(info.value) == (f"rFLEX port {base.path} is in use by another driver in this process "
                                   f"(pid {os.getpid()})")
    finally:
        first.close()
    second = RflexRobot(base.path)
    second.close()
    assert open_fds() == fds, "the lock file and the port are closed with the driver"
    assert not lock_path(base.path).exists(), "a released lock leaves no file behind"


def test_another_path_to_the_same_device_is_refused_by_the_device_lock(base) -> None:
    device = os.path.realpath(base.path)  # the pty itself, not the symlink the port lock is named after
    assert device != base.path
    with RflexRobot(base.path):
        with pytest.raises(LinkError) as info:
            RflexRobot(device)
        assert str(info.value) == f"rFLEX port {device} is in use by another program (the device is locked)"
    RflexRobot(device).close()


def test_a_port_held_by_another_process_is_refused_with_its_pid(base) -> None:
    child = subprocess.Popen([sys.executable, "-c", HOLDER, base.path], cwd=REPO, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        with pytest.raises(LinkError) as info:
            RflexRobot(base.path)
        assert str(info.value) == f"rFLEX port {base.path} is in use by another process (pid {child.pid})"
    finally:
        assert child.stdin is not None
        child.stdin.close()
        assert child.wait(timeout=10) == 0
        child.stdout.close()
    RflexRobot(base.path).close()  # the holder's exit freed it


def test_a_killed_holder_frees_the_port(base) -> None:
    """The kernel drops a flock when its holder dies: a stale lock file never blocks the port."""
    child = subprocess.Popen([sys.executable, "-c", HOLDER, base.path], cwd=REPO, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None and child.stdout.readline().strip() == "ready"
    child.kill()
    child.wait(timeout=10)
    child.stdout.close()
    assert child.stdin is not None
    child.stdin.close()
    assert lock_path(base.path).exists()
    RflexRobot(base.path).close()


def test_a_port_that_cannot_be_opened_leaves_no_lock_behind(tmp_path: Path) -> None:
    missing = str(tmp_path / "ttyNOPE")
    for _ in range(2):  # the second attempt fails the same way, not as "in use"
        with pytest.raises(LinkError, match="cannot open rFLEX port"):
            RflexRobot(missing)
    PortLock(missing).release()


def test_lock_files_are_named_after_the_port(tmp_path: Path) -> None:
    assert lock_path("/dev/ttyS1", tmp_path).name.startswith("viewpoint-port-dev_ttyS1-")
    assert lock_path("/dev/ttyS1", tmp_path) == lock_path("/dev/../dev/ttyS1", tmp_path)
    assert lock_path("/dev/tty_S1", tmp_path) != lock_path("/dev/tty/S1", tmp_path)
    long = lock_path("/dev/" + "x" * 500, tmp_path)
    assert len(long.name) < 120
    lock = PortLock("/dev/ttyS1", tmp_path)
    try:
        assert lock_path("/dev/ttyS1", tmp_path).read_text() == f"{os.getpid()}\n"
        with pytest.raises(LinkError, match=r"^rFLEX port /dev/ttyS1 is in use by another driver in this process"):
            PortLock("/dev/ttyS1", tmp_path)
    finally:
        lock.release()
        lock.release()  # idempotent
    PortLock("/dev/ttyS1", tmp_path).release()


def test_an_unwritable_lock_folder_is_a_one_line_link_error(tmp_path: Path) -> None:
    with pytest.raises(LinkError) as info:
        PortLock("/dev/ttyS1", tmp_path / "no" / "such" / "folder")
    assert str(info.value).startswith("cannot lock rFLEX port /dev/ttyS1: lock file ") and "\n" not in str(info.value)


def test_a_lock_taken_on_a_file_its_holder_just_removed_is_retaken_on_the_current_file(tmp_path: Path,
                                                                                      monkeypatch) -> None:
    """The release race: a taker opens the file, the holder releases (unlinks, unlocks), the taker's flock succeeds
    on the removed file. It must notice and lock the file now at the path, so the next taker is refused."""
    import fcntl

    path = lock_path("/dev/ttyS1", tmp_path)
    real_flock = fcntl.flock
    locked: list[int] = []

    def flock_after_a_release(fd: int, operation: int) -> None:
        if not locked:
            os.unlink(path)  # the holder releases between this taker's open and its flock
        locked.append(os.fstat(fd).st_ino)
        real_flock(fd, operation)

    monkeypatch.setattr(fcntl, "flock", flock_after_a_release)
    lock = PortLock("/dev/ttyS1", tmp_path)
    monkeypatch.setattr(fcntl, "flock", real_flock)
    try:
        assert len(locked) == 2 and locked[1] == path.stat().st_ino  # retried, and holds the file at the path
        with pytest.raises(LinkError, match="in use by another driver in this process"):
            PortLock("/dev/ttyS1", tmp_path)
    finally:
        lock.release()
