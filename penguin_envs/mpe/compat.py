"""The one place that knows mpe2's and PettingZoo's version-dependent names.

mpe2 renames its environment modules between releases (``simple_spread_v3`` in 1.1,
``simple_spread_v4`` in 1.2) and keeps its scenario and world classes in the private
``mpe2._mpe_utils`` package. Every other module imports those names from here, so that
supporting a new mpe2 release means editing this file only.

The supported ranges are those of ``setup.cfg`` (a test keeps them equal), and both ends are
exercised: ``make test`` runs the suite on the locked versions, ``make test-oldest`` on the
lowest versions the ranges allow and ``make test-latest`` on the newest. An installed version
outside a range raises :class:`ImportError` at import, naming the version and the range.
"""

from __future__ import annotations

import re
from importlib.metadata import PackageNotFoundError, version

#: ``package: (lowest supported, first unsupported)``, as in ``setup.cfg``'s ``install_requires``.
SUPPORTED_RANGES: dict[str, tuple[str, str]] = {"mpe2": ("1.1.1", "2"), "pettingzoo": ("1.25", "2")}


def release(text: str) -> tuple[int, ...]:
    """The numeric release of a version string: ``"1.2.0rc1"`` -> ``(1, 2, 0)``."""
    match = re.match(r"\d+(\.\d+)*", text)
    if match is None:
        raise ValueError(f"cannot read a release number from version {text!r}")
    return tuple(int(part) for part in match.group().split("."))


def check_version(package: str, installed: str) -> tuple[int, ...]:
    """The release of ``installed`` if it lies in ``package``'s supported range.

    :raises ImportError: naming the installed version and the supported range otherwise.
    """
    low, high = SUPPORTED_RANGES[package]
    found = release(installed)
    if not release(low) <= found < release(high):
        raise ImportError(
            f"sb3-penguin supports {package}>={low},<{high}, but {package} {installed} is installed; "
            f'install a supported release, e.g. pip install "{package}>={low},<{high}"'
        )
    return found


def installed_version(package: str) -> str:
    """The installed distribution version of ``package``.

    :raises ImportError: if it is not installed.
    """
    try:
        return version(package)
    except PackageNotFoundError as error:
        low, high = SUPPORTED_RANGES[package]
        raise ImportError(f'{package} is not installed; pip install "{package}>={low},<{high}"') from error


MPE2_VERSION = check_version("mpe2", installed_version("mpe2"))
PETTINGZOO_VERSION = check_version("pettingzoo", installed_version("pettingzoo"))

# The scenario modules and the private classes our scenarios subclass or build on.
from mpe2._mpe_utils.core import Action, Agent, Entity, Landmark, World  # noqa: E402
from mpe2._mpe_utils.simple_env import SimpleEnv  # noqa: E402
from mpe2.simple_spread import simple_spread  # noqa: E402
from mpe2.simple_tag import simple_tag  # noqa: E402

# The public environment modules, renamed from _v3 to _v4 in mpe2 1.2.
if MPE2_VERSION >= (1, 2):
    from mpe2 import simple_spread_v4 as simple_spread_env  # noqa: E402
    from mpe2 import simple_tag_v4 as simple_tag_env  # noqa: E402
else:
    from mpe2 import simple_spread_v3 as simple_spread_env  # noqa: E402
    from mpe2 import simple_tag_v3 as simple_tag_env  # noqa: E402

#: mpe2 1.2 checks ``scenario.is_terminal`` before ``max_cycles`` (success on the last cycle is a
#: termination); 1.1 let the time limit win. Our IDs never terminate early, so neither order
#: changes them (``tests/test_envs_variants.py`` checks that no ID's scenario can terminate).
TERMINAL_BEFORE_TIME_LIMIT = MPE2_VERSION >= (1, 2)

__all__ = [
    "MPE2_VERSION",
    "PETTINGZOO_VERSION",
    "SUPPORTED_RANGES",
    "TERMINAL_BEFORE_TIME_LIMIT",
    "Action",
    "Agent",
    "Entity",
    "Landmark",
    "SimpleEnv",
    "World",
    "check_version",
    "release",
    "simple_spread",
    "simple_spread_env",
    "simple_tag",
    "simple_tag_env",
]
