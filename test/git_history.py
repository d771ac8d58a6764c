"""The package's source as an earlier commit had it, for tests that compare a rewrite with what it replaced."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import lipm_mpc_ros

ROOT = Path(lipm_mpc_ros.__file__).resolve().parents[1]


def source_at(commit: str, path: str) -> str:
    """The text of ``path`` (relative to the repository) at ``commit``; skips the test where git or the commit is
    missing (an archive, a shallow clone)."""
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{path}"], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError) as error:
        pytest.skip(f"git is not available: {error}")
    if done.returncode:
        pytest.skip(f"commit {commit} is not in this clone: {done.stderr.strip()}")
    return done.stdout
