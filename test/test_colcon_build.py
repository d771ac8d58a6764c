"""The package builds with colcon as an ament_python package, and pip-installs too.

colcon and pip read the same setup.py but put console scripts in different
places: ``colcon build`` runs ``setup.py install``/``develop``, which honour
setup.cfg's ``[install] install_scripts`` / ``[develop] script_dir`` and put
them in ``<prefix>/lib/lipm_mpc_ros/`` (where ``ros2 run`` looks); ``pip
install [-e] .`` builds a wheel, which ignores those sections, so the scripts
land in the venv's ``bin/`` (what the Makefile relies on). Both are checked.

colcon, ament_package and ament_index_python are installed from PyPI into a
throwaway venv made from this interpreter's base Python (uv makes that a few
seconds with a warm cache). Without network the install fails and so does the
test: it never skips.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PKG = "lipm_mpc_ros"
# The console scripts setup.py declares (``name = lipm_mpc_ros.module:main``).
EXECUTABLES = tuple(re.findall(r"['\"](\w+) = lipm_mpc_ros\.[\w.]+:main['\"]",
                               (Path(__file__).resolve().parents[1] / "setup.py").read_text()))
assert {"mpc_node", "fake_robot_node", "footstep_plan_publisher", "simulate"} <= set(EXECUTABLES), EXECUTABLES
TOOLS = ("colcon-common-extensions", "ros-jazzy-ament-package", "ros-jazzy-ament-index-python")
PACKAGE_FILES = ("package.xml", "setup.py", "setup.cfg")
PACKAGE_DIRS = ("resource", PKG, "config")
COPY_IGNORE = shutil.ignore_patterns(
    ".venv", "build", "install", "log", "__pycache__", ".git", "*.egg-info", ".pytest_cache", ".hypothesis"
)
# Environment that must not leak from the test run into the tools (the ROS
# wheels' re-exec guard, an activated venv, a sourced ROS workspace).
LEAKY_ENV = (
    "_ROS_WHEELS_BOOTSTRAP_COMPLETE",
    "VIRTUAL_ENV",
    "PYTHONPATH",
    "PYTHONHOME",
    "AMENT_PREFIX_PATH",
    "COLCON_PREFIX_PATH",
    "CMAKE_PREFIX_PATH",
)


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in LEAKY_ENV}
    env.setdefault("HOME", str(Path.home()))
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env.update(extra)
    return env


def _run(cmd: list[str], *, timeout: float, cwd: Path | None = None, env: dict[str, str] | None = None) -> str:
    """Run ``cmd``; fail the test with its output if it fails or times out."""
    try:
        proc = subprocess.run(
            [str(c) for c in cmd],
            cwd=cwd,
            env=env if env is not None else _env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as error:
        out = error.output.decode(errors="replace") if isinstance(error.output, bytes) else (error.output or "")
        pytest.fail(f"timed out after {timeout} s: {' '.join(map(str, cmd))}\n{out[-4000:]}")
    if proc.returncode != 0:
        pytest.fail(f"exit {proc.returncode}: {' '.join(map(str, cmd))}\n{proc.stdout[-4000:]}")
    return proc.stdout


def _base_python() -> str:
    """The Python 3.12 this venv was made from (the ROS wheels are cp312 only)."""
    return getattr(sys, "_base_executable", None) or sys.executable


def _uv() -> str | None:
    return shutil.which("uv", path=str(Path(sys.executable).parent)) or shutil.which("uv")


def _make_venv(path: Path, packages: list[str]) -> Path:
    """A fresh venv at ``path`` with ``packages`` installed; returns its python."""
    uv = _uv()
    python = path / "bin" / "python"
    if uv:
        _run([uv, "venv", "--quiet", "--python", _base_python(), path], timeout=120)
        if packages:
            _run([uv, "pip", "install", "--python", python, *packages], timeout=600)
    else:
        _run([_base_python(), "-m", "venv", path], timeout=120)
        if packages:
            _run([python, "-m", "pip", "install", "--quiet", *packages], timeout=900)
    return python


def _copy_package(dest: Path) -> Path:
    dest.mkdir(parents=True)
    for name in PACKAGE_FILES:
        shutil.copy2(REPO / name, dest / name)
    for name in PACKAGE_DIRS:
        shutil.copytree(REPO / name, dest / name, ignore=COPY_IGNORE)
    return dest


def _config_files() -> list[Path]:
    """Config files setup.py installs, relative to config/."""
    files = sorted(p.relative_to(REPO / "config") for p in (REPO / "config").glob("*.yaml"))
    files += sorted(p.relative_to(REPO / "config") for p in (REPO / "config" / "plans").glob("*.yaml"))
    return files


@pytest.fixture(scope="module")
def tools_python(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Python of a throwaway venv with colcon, ament_package and ament_index_python."""
    return _make_venv(tmp_path_factory.mktemp("colcon-tools") / "venv", list(TOOLS))


def test_config_files_present() -> None:
    names = {str(p) for p in _config_files()}
    for expected in ("lipm_mpc.yaml", "fake_robot.yaml", "footstep_plan_publisher.yaml", "plans/straight.yaml"):
        assert expected in names


@pytest.mark.parametrize("mode", ["install", "symlink-install"])
def test_colcon_build(tools_python: Path, tmp_path: Path, mode: str) -> None:
    ws = tmp_path / "ws"
    _copy_package(ws / "src" / PKG)
    tools_bin = tools_python.parent
    env = _env(PATH=f"{tools_bin}{os.pathsep}{os.environ.get('PATH', '')}", COLCON_HOME=str(tmp_path / "colcon_home"))
    cmd = [tools_bin / "colcon", "build", "--base-paths", "src", "--packages-select", PKG]
    if mode == "symlink-install":
        cmd.append("--symlink-install")
    _run(cmd, cwd=ws, env=env, timeout=300)

    prefix = ws / "install" / PKG
    for exe in EXECUTABLES:
        script = prefix / "lib" / PKG / exe
        assert script.is_file(), f"{script} missing: `ros2 run {PKG} {exe}` would not find it"
        assert os.access(script, os.X_OK), f"{script} is not executable"
        assert not (prefix / "bin" / exe).exists(), f"{exe} also landed in bin/"
    share = prefix / "share" / PKG
    assert (share / "package.xml").is_file()
    for rel in _config_files():
        assert (share / "config" / rel).is_file(), f"config/{rel} not installed"
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG
    assert marker.is_file(), "ament index marker missing (package.xml rejected by catkin_pkg?)"

    # A shell that sourced the workspace finds the package through the ament
    # index and imports it from the workspace. (setup.bash fails under set -u.)
    probe = (
        "import json, os, lipm_mpc_ros\n"
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
        f"share = get_package_share_directory({PKG!r})\n"
        "print('PROBE ' + json.dumps({"
        f"'prefix': get_package_prefix({PKG!r}), 'share': share, "
        "'config': os.path.isfile(os.path.join(share, 'config', 'lipm_mpc.yaml')), "
        "'plan': os.path.isfile(os.path.join(share, 'config', 'plans', 'straight.yaml')), "
        "'module': lipm_mpc_ros.__file__}))\n"
    )
    out = _run(
        ["bash", "-c", 'source install/setup.bash && "$PROBE_PYTHON" -c "$PROBE_CODE"'],
        cwd=ws,
        env=_env(PROBE_PYTHON=str(tools_python), PROBE_CODE=probe),
        timeout=60,
    )
    lines = [line for line in out.splitlines() if line.startswith("PROBE ")]
    assert lines, out
    found = json.loads(lines[-1][len("PROBE "):])
    assert Path(found["prefix"]).parts[-2:] == ("install", PKG), found
    assert Path(found["prefix"]).resolve() == prefix.resolve(), found
    assert Path(found["share"]).resolve() == share.resolve(), found
    assert found["config"] and found["plan"], found
    assert Path(found["module"]).resolve().is_relative_to(ws.resolve()), found


@pytest.mark.parametrize("installer", ["uv", "pip"])
def test_pip_editable_install_puts_scripts_in_venv_bin(tmp_path: Path, installer: str) -> None:
    """setup.cfg's lib/ script dir is for colcon only; a wheel install ignores it."""
    if installer == "uv" and _uv() is None:
        pytest.fail("uv not found next to the test interpreter (make venv installs it)")
    src = _copy_package(tmp_path / "src" / PKG)
    venv = tmp_path / "venv"
    if installer == "uv":
        python = _make_venv(venv, [])
        _run([_uv(), "pip", "install", "--python", python, "--no-deps", "-e", src], timeout=300)
    else:
        _run([_base_python(), "-m", "venv", venv], timeout=120)
        python = venv / "bin" / "python"
        _run([python, "-m", "pip", "install", "--quiet", "--no-deps", "-e", src], timeout=600)
    for exe in EXECUTABLES:
        script = venv / "bin" / exe
        assert script.is_file() and os.access(script, os.X_OK), f"{script} missing"
        assert not (venv / "lib" / PKG / exe).exists()
    assert "lipm_mpc_ros.ros.mpc_node" in (venv / "bin" / "mpc_node").read_text()
