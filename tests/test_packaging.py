"""The wheel: built from this checkout, installed (not editable) into a fresh venv, it runs with its shipped scenes.

Nothing is downloaded: the wheel is built without build isolation (setuptools from the running interpreter), and the
fresh venv sees the running interpreter's site-packages (``--system-site-packages`` for the venv's own base, a
``.pth`` file for this venv's), with ``--no-deps`` so pip installs only the wheel. The venv's own site-packages come
first, so ``import core`` finds the installed copy and never the checkout (the commands also run outside the repo).
"""

from __future__ import annotations

import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import time
import urllib.request
import venv
import zipfile
from pathlib import Path

import pytest

from core.scene import DEFAULT_SCENE, SCENES_DIR

ROOT = Path(__file__).resolve().parents[1]


#: What a build must not see or write into: the checkout's untracked state (.gitignore's folders).
_NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build", "runs", "test-output",
                                     ".pytest_cache", ".hypothesis")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A wheel of this checkout, built without network access from a copy (setuptools writes build/ and egg-info
    next to the sources, which must not land in a working tree that others share)."""
    source = tmp_path_factory.mktemp("source") / "viewpoint"
    shutil.copytree(ROOT, source, ignore=_NOT_SOURCE)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out),
                    str(source)], check=True, capture_output=True, text=True, timeout=300)
    (built,) = out.glob("viewpoint_control-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``viewpoint`` script of a fresh venv with only the wheel installed into it."""
    env_dir = tmp_path_factory.mktemp("venv")
    venv.create(env_dir, system_site_packages=True, with_pip=False)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             check=True, capture_output=True, text=True).stdout.strip()
    # This venv's packages (numpy, numba, viser...) after the fresh venv's own: the installed wheel wins.
    (Path(purelib) / "parent_env.pth").write_text("\n".join(_parent_site_dirs()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                    str(wheel)], check=True, capture_output=True, text=True, timeout=300)
    return env_dir / "bin" / "viewpoint"


def _parent_site_dirs() -> list[str]:
    """The running interpreter's site-packages folders. Listed in a ``.pth`` file they join ``sys.path`` without their
    own ``.pth`` files being run, so this checkout's editable-install finder stays out of the fresh venv."""
    return sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib"), *site.getsitepackages()})


def _run(script: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    # No PYTHONPATH and a working directory outside the checkout: only installed files can be imported.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([str(script), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_the_wheel_ships_every_scene_and_rig(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.relative_to(ROOT).as_posix() for p in SCENES_DIR.rglob("*.toml"))
    assert shipped and f"static_scenes/{DEFAULT_SCENE}.toml" in shipped
    assert [p for p in shipped if p not in names] == []


def test_installed_viewpoint_checks_the_default_scene_outside_the_repo(installed: Path, tmp_path: Path) -> None:
    res = _run(installed, "check-scene", DEFAULT_SCENE, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"{DEFAULT_SCENE}: ok: {DEFAULT_SCENE}, ")


#: How long the installed console may take to serve its page (s): numba compiles the planner's kernels at start-up.
CONSOLE_START_S = 120.0


def test_installed_viewpoint_serves_the_console_with_the_default_scene(installed: Path, tmp_path: Path) -> None:
    """``viewpoint console`` from the wheel: it loads the default scene, serves the page, and keeps its runs in the
    working directory."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.Popen([str(installed), "console", "--port", "0", "--observations", "simulated"], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = _console_url(proc)
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        assert list((tmp_path / "runs").glob(f"*-{DEFAULT_SCENE}"))
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _console_url(proc: subprocess.Popen[str]) -> str:
    """The URL in the console's ``viewpoint console: URL  (scene NAME)`` line, which must name the default scene."""
    assert proc.stdout is not None
    deadline = time.monotonic() + CONSOLE_START_S
    for line in proc.stdout:  # blocks per line; the console prints its banner and then this line
        match = re.match(r"viewpoint console: (http://\S+)\s+\(scene (\w+)\)", line)
        if match:
            assert match.group(2) == DEFAULT_SCENE
            return match.group(1)
        assert time.monotonic() < deadline, "the console did not start in time"
    raise AssertionError(f"the console exited with {proc.wait()} before serving")


def test_installed_viewpoint_finds_its_scenes_in_the_installed_package(installed: Path, tmp_path: Path) -> None:
    """The scenes come from the venv, not from the checkout the test runs in."""
    python = installed.parent / "python"
    res = subprocess.run([str(python), "-c", "from core.scene import SCENES_DIR; print(SCENES_DIR)"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert res.returncode == 0, res.stderr
    scenes = Path(res.stdout.strip())
    assert scenes.is_relative_to(installed.parents[1]) and (scenes / f"{DEFAULT_SCENE}.toml").is_file()


def test_installed_viewpoint_prints_its_version(installed: Path, tmp_path: Path) -> None:
    res = _run(installed, "--version", cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.split() == ["viewpoint", _project_version()]


def _project_version() -> str:
    import tomllib

    return str(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"])
