"""The mpe2 / PettingZoo compatibility module: supported ranges, the import-time error, and that
no other module reaches for a versioned or private mpe2 name."""

from __future__ import annotations

import configparser
import re
import subprocess
import sys

import pytest
from conftest import ROOT

from penguin_envs.mpe import compat


def setup_cfg_ranges() -> dict[str, str]:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    requirements = config["options"]["install_requires"].split("\n")
    return {
        re.split(r"[<>=]", line)[0]: line
        for line in (r.strip() for r in requirements)
        if line and "#" not in line
    }


@pytest.mark.parametrize("package", sorted(compat.SUPPORTED_RANGES))
def test_supported_range_is_setup_cfg_range(package: str) -> None:
    low, high = compat.SUPPORTED_RANGES[package]
    assert setup_cfg_ranges()[package] == f"{package}>={low},<{high}"


@pytest.mark.parametrize(
    ("package", "installed", "supported"),
    [("mpe2", "1.2.0", True), ("mpe2", "1.1.1", True), ("mpe2", "1.1.0", False), ("mpe2", "2.0.0", False)]
    + [("pettingzoo", "1.25.0", True), ("pettingzoo", "1.28.0", True), ("pettingzoo", "1.24.3", False)],
)
def test_check_version_accepts_the_range_and_names_it_otherwise(package, installed, supported) -> None:
    if supported:
        assert compat.check_version(package, installed) == compat.release(installed)
    else:
        low, high = compat.SUPPORTED_RANGES[package]
        with pytest.raises(
            ImportError, match=rf"{package} {installed} is installed.*{package}>={low},<{high}"
        ):
            compat.check_version(package, installed)


def test_release_reads_pre_and_local_versions() -> None:
    assert compat.release("1.2.0rc1") == (1, 2, 0) and compat.release("2.13.0+cpu") == (2, 13, 0)
    with pytest.raises(ValueError, match="'dev'"):
        compat.release("dev")


@pytest.mark.parametrize("fake", ["1.0.3", "2.1.0"])
def test_building_an_mpe_env_with_an_unsupported_mpe2_fails_at_once(fake: str) -> None:
    """One clear error when mpe2 is first imported (not a missing attribute later), in a fresh
    interpreter; ``import penguin_envs`` itself imports no simulator."""
    code = (
        "import importlib.metadata as m\n"
        "real = m.version\n"
        f"m.version = lambda name: {fake!r} if name == 'mpe2' else real(name)\n"
        "import penguin_envs\n"
        "penguin_envs.parallel_env('Spread-v0')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert (
        last.startswith("ImportError:") and f"mpe2 {fake} is installed" in last and "mpe2>=1.1.1,<2" in last
    )


def test_the_installed_versions_pick_the_matching_module_names() -> None:
    suffix = "_v4" if compat.MPE2_VERSION >= (1, 2) else "_v3"
    assert compat.simple_spread_env.__name__ == f"mpe2.simple_spread{suffix}"
    assert compat.simple_tag_env.__name__ == f"mpe2.simple_tag{suffix}"
    assert compat.TERMINAL_BEFORE_TIME_LIMIT == (compat.MPE2_VERSION >= (1, 2))


#: A versioned mpe2 env module (simple_spread_v3), a private mpe2 module, or any direct mpe2 import.
FORBIDDEN = re.compile(r"simple_[a-z_]+_v\d|mpe2\._mpe_utils|^\s*(from|import) mpe2\b", re.MULTILINE)


def test_only_the_compat_module_imports_mpe2_names() -> None:
    offenders = []
    for folder in ("sb3_penguin", "penguin_envs", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.relative_to(ROOT).as_posix() in ("penguin_envs/mpe/compat.py", "tests/test_compat.py"):
                continue
            offenders += [
                f"{path.relative_to(ROOT)}: {m.group()}" for m in FORBIDDEN.finditer(path.read_text())
            ]
    assert not offenders, offenders


def test_the_forbidden_pattern_catches_what_it_is_for() -> None:
    """Negative control of the scan above."""
    for line in (
        "from mpe2 import simple_spread_v3",
        "from mpe2._mpe_utils.core import World",
        "import mpe2",
    ):
        assert FORBIDDEN.search(line), line
    assert not FORBIDDEN.search("from penguin_envs.mpe.compat import simple_spread_env")
