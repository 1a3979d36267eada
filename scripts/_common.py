"""Helpers shared by the scripts: provenance records and output folders."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

_PACKAGES = (
    "eha-gym",
    "gymnasium",
    "numpy",
    "scipy",
    "stable-baselines3",
    "sb3-contrib",
    "torch",
    "osqp",
    "matplotlib",
)


def git_commit() -> str | None:
    """The repository's HEAD commit (with '-dirty' if the tree has changes), or None."""
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return sha + ("-dirty" if dirty else "")


def versions() -> dict[str, str | None]:
    """Installed versions of the packages that shape the numbers."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict[str, Any]:
    """Command, commit, versions and machine of this run."""
    return {
        "command": " ".join(["python", *sys.argv]),
        "commit": git_commit(),
        "versions": versions(),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
    }


def require_writable_dir(path: str | os.PathLike[str]) -> Path:
    """Create ``path`` if needed and check that files can be written in it.

    Raises SystemExit with a clear message otherwise (before any work is done).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".write-test-"):
            pass
    except OSError as e:
        raise SystemExit(
            f"error: output folder {str(p)!r} is not writable: {e.strerror or e}"
        ) from e
    return p


def atomic_write_text(path: Path, text: str) -> None:
    """Write a file so that a crash never leaves it half-written."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def json_object_arg(text: str | None, what: str) -> dict[str, Any]:
    """Parse a command-line JSON object (inline, or the path of a JSON file)."""
    if text is None:
        return {}
    source = text
    if not text.lstrip().startswith("{") and Path(text).is_file():
        source = Path(text).read_text()
    try:
        value = json.loads(source)
    except ValueError as e:
        raise ValueError(
            f"--{what} must be a JSON object or a JSON file, got {text!r}: {e}"
        ) from e
    if not isinstance(value, dict):
        raise ValueError(f"--{what} must be a JSON object, got {text!r}")
    return value
