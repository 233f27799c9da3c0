"""Where a result came from: the repository's commit and the library versions, recorded in cell.json,
agent.pt and the report's provenance table."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIBRARIES = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy", "pandas", "pyarrow")


def library_versions() -> dict[str, str]:
    """Python's version and each installed library's of :data:`LIBRARIES`."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def git_commit() -> str | None:
    """HEAD's commit, with '-dirty' when tracked files differ from it; None outside a git checkout (an
    installed wheel, git missing)."""
    try:
        sha = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (sha + ("-dirty" if dirty else "")) if sha else None
