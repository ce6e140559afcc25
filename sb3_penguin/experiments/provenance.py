"""Where a run came from: the git commit, the package versions and the lock, stored with every run."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import platform
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

#: The checkout this package sits in (for an installed wheel: its site-packages folder).
REPOSITORY = Path(__file__).resolve().parents[2]
#: Where a wheel ships ``zoo_configs/`` (``sb3_penguin/zoo_configs``).
PACKAGED_CONFIGS = Path(__file__).resolve().parents[1] / "zoo_configs"


def _git(*args: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(
            ["git", *args], cwd=REPOSITORY, capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None


def git_commit() -> str:
    """The current git commit of the project (``unknown`` outside a checkout)."""
    out = _git("rev-parse", "HEAD")
    return (out.stdout.strip() if out is not None and out.returncode == 0 else "") or "unknown"


def git_dirty(exclude: Path | None = None) -> bool | None:
    """Whether tracked files other than results differ from the commit (None outside a checkout).

    Changes under ``results/`` never count (a grid commits its runs while it, or another grid,
    writes there), nor, where given, under ``exclude``: the results folder being written.
    """
    pathspec = ["--", ".", ":(exclude)results"]
    if exclude is not None:
        try:
            pathspec.append(f":(exclude){Path(exclude).resolve().relative_to(REPOSITORY)}")
        except ValueError:  # outside the checkout: nothing of it is tracked
            pass
    out = _git("status", "--porcelain", "--untracked-files=no", *pathspec)
    return bool(out.stdout.strip()) if out is not None and out.returncode == 0 else None


@functools.cache
def imported_at_commit() -> str:
    """The commit of the code this process runs: :func:`git_commit` at this function's first call.

    A long-lived process runs the code it imported, even if HEAD moves on later, so each entry
    point calls this at its start (the reproduce CLI, each grid worker) and every later call,
    :func:`run_metadata`'s included, returns that commit, not HEAD at each run's start.
    """
    return git_commit()


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


#: Distributions whose versions every run records (``config.yml`` -> ``versions``).
RECORDED_PACKAGES = (
    "mpe2",
    "pettingzoo",
    "highway-env",
    "supersuit",
    "numpy",
    "stable-baselines3",
    "gymnasium",
    "torch",
)
#: The committed lock, present in a checkout (an installed wheel has none).
LOCK_FILE = REPOSITORY / "requirements" / "lock.txt"


def locked_versions(lock_file: Path = LOCK_FILE) -> dict[str, str]:
    """``{distribution: version}`` of the ``name==version`` lines of a lock file (names normalised)."""
    pins = {}
    for line in lock_file.read_text().splitlines():
        name, sep, pinned = line.partition("==")
        if sep and not line.startswith((" ", "#")):
            pins[normalize_name(name)] = pinned.strip()
    return pins


def normalize_name(name: str) -> str:
    """A distribution name in PEP 503 form: ``Stable_Baselines3`` -> ``stable-baselines3``."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_record(lock_file: Path = LOCK_FILE) -> dict[str, Any]:
    """The lock's SHA-256 and the recorded packages whose installed version differs from it."""
    if not lock_file.is_file():
        return {"lock_sha256": None, "lock_note": f"no lock at {lock_file} (installed outside a checkout)"}
    pins = locked_versions(lock_file)
    differ = {}
    for name in RECORDED_PACKAGES:
        installed, locked = package_version(name), pins.get(name)
        if locked is None or release_of(installed) != release_of(locked):
            differ[name] = {"installed": installed, "locked": locked}
    return {"lock_sha256": hashlib.sha256(lock_file.read_bytes()).hexdigest(), "differs_from_lock": differ}


def release_of(text: str | None) -> str | None:
    """A version without its local label: ``2.13.0+cpu`` -> ``2.13.0``."""
    return None if text is None else text.split("+")[0]


def package_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None (read without importing it)."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def run_metadata() -> dict[str, Any]:
    """Package versions, the lock's hash, platform and git commit, stored with every run."""
    import sb3_penguin

    return {
        "sb3_penguin": sb3_penguin.__version__,
        **{normalize_name(name).replace("-", "_"): package_version(name) for name in RECORDED_PACKAGES},
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "git_commit": imported_at_commit(),
        **lock_record(),
    }
