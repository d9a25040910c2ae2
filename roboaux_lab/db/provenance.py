"""What code and environment produced an attempt: cheap to collect, never fails."""

from __future__ import annotations

import platform
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

_GIT_TIMEOUT_S = 2.0
_PACKAGES = {"torch": "torch", "gymnasium": "gymnasium", "mujoco": "mujoco", "roboaux": "roboaux-lab"}


@dataclass(frozen=True, slots=True)
class Provenance:
    git_commit: str | None
    git_dirty: bool | None
    """True if tracked or untracked files differ from the commit; None without git."""
    python_version: str
    torch_version: str | None
    gymnasium_version: str | None
    mujoco_version: str | None
    roboaux_version: str | None
    host: str
    command: str


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    # Run where the package lives: that is the code being recorded, whatever the cwd.
    try:
        done = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=_GIT_TIMEOUT_S,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout


def collect_provenance() -> Provenance:
    """Git commit and dirty flag, Python and package versions, host and command line.

    Versions come from ``importlib.metadata`` (nothing is imported, so no torch import); git runs
    with a short timeout, and any missing piece is None rather than an error.

    Returns:
        A :class:`Provenance`.
    """
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain") if commit else None
    versions = {name: _version(dist) for name, dist in _PACKAGES.items()}
    return Provenance(
        git_commit=(commit.strip() or None) if commit else None,
        git_dirty=bool(status.strip()) if status is not None else None,
        python_version=platform.python_version(),
        torch_version=versions["torch"],
        gymnasium_version=versions["gymnasium"],
        mujoco_version=versions["mujoco"],
        roboaux_version=versions["roboaux"],
        host=socket.gethostname(),
        command=shlex.join(sys.argv),
    )
