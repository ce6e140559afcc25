"""The configuration of the MPE IDs: one table of variants, HighwayEnv-style ``default_config``.

Every ID is a row: a base scenario (``"spread"`` or ``"tag"``, built on mpe2's ``simple_spread``
and ``simple_tag``) plus the keyword arguments of its asymmetries. The defaults of a base live in
:data:`BASE_DEFAULTS`, the paper's values of each variant in :data:`VARIANTS`, and nowhere else.
Any keyword argument of a base can be passed to any ID, so new variants (a bias of 0.6, a different
penalty region, bias *and* decoys) need no new code::

    penguin_envs.make_vec_env("SpreadBias-v0", obs_bias=(0.6, 0.0))
    gymnasium.make("Tag-v0", safety_penalty=-15.0, n_decoys=1)
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from penguin_envs.families import MPE_IDS, unknown_id_error

INF = math.inf

#: Region of the paper's Safety variants: the open upper-right quadrant ``x > 0, y > 0``,
#: as ``(x_min, y_min, x_max, y_max)``.
UPPER_RIGHT_QUADRANT = (0.0, 0.0, INF, INF)

#: Real landmarks of SpreadDecoy (paper appendix).
SPREAD_DECOY_LANDMARKS = ((1.5, 0.9), (-0.9, 0.0), (-0.5, -0.5))
#: Real (static) evader of TagDecoy (paper appendix).
TAG_DECOY_EVADER = ((0.75, 0.75),)

_COMMON_DEFAULTS: dict[str, Any] = {
    # number of learning agents: spread agents (and landmarks), or tag pursuers
    "n_agents": 3,
    # episode length; mpe2's default, the paper does not state another
    "max_cycles": 25,
    # shift added to the *observed* positions of non-team entities (Bias)
    "obs_bias": (0.0, 0.0),
    # reward added per step per agent inside ``safety_region`` (Safety); 0 disables it
    "safety_penalty": 0.0,
    "safety_region": UPPER_RIGHT_QUADRANT,
    # resample the agents' start positions until none is inside ``safety_region``
    "spawn_outside_region": False,
    # static positions of the real objective(s); None keeps mpe2's random placement (Decoy)
    "objective_positions": None,
    # decoys: same node type as the objective, random-walk motion, no reward (Decoy)
    "n_decoys": 0,
    "decoy_force_std": 2.0,
    "decoy_max_speed": 1.0,
    "decoy_bound": 1.0,
}

#: Defaults of each base scenario: the complete list of keyword arguments it accepts.
BASE_DEFAULTS: dict[str, dict[str, Any]] = {
    "spread": {
        **_COMMON_DEFAULTS,
        # mpe2's mixing of the global (landmark) and local (collision) rewards
        "local_ratio": 0.5,
    },
    "tag": {
        **_COMMON_DEFAULTS,
        "n_obstacles": 2,
        # The scripted evader (paper appendix): direction = normalise(-centre_weight * x +
        # cap(repulsion / N * sum_j (x - x_j) / |x - x_j|^2, repulsion_cap)), magnitude
        # force_norm (= 1/3, "normalised and divided by 3"), then multiplied by force_scale.
        # mpe2 does not scale a scripted force by accel; force_scale = 4 = mpe2's evader accel
        # treats the heuristic's output as the evader's action, as SimpleEnv would scale it.
        # Terminal speed: force_scale * force_norm * dt / damping = 4/3 * 0.1 / 0.25 = 0.533.
        "evader_force_scale": 4.0,
        "evader_force_norm": 1.0 / 3.0,
        "evader_repulsion": 0.3,
        "evader_repulsion_cap": 2.0,
        "evader_centre_weight": 1.0,
    },
}


@dataclass(frozen=True)
class Variant:
    """One row of the table: an ID, its base scenario and the paper's asymmetry kwargs.

    :param env_id: the Gymnasium ID.
    :param base: key into :data:`BASE_DEFAULTS`.
    :param overrides: keyword arguments that differ from the base defaults.
    :param summary: one line for the docs and error messages.
    """

    env_id: str
    base: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    summary: str = ""


#: The eight IDs of the paper's MPE suite.
VARIANTS: tuple[Variant, ...] = (
    Variant("Spread-v0", "spread", {}, "3 agents cover 3 landmarks; fully O(2)-symmetric"),
    Variant("SpreadBias-v0", "spread", {"obs_bias": (0.3, 0.0)}, "landmarks observed shifted by +0.3 in x"),
    Variant(
        "SpreadSafety-v0",
        "spread",
        {"safety_penalty": -5.0, "spawn_outside_region": True},
        "-5 per agent per step inside x > 0, y > 0; agents never spawn there",
    ),
    Variant(
        "SpreadDecoy-v0",
        "spread",
        {"objective_positions": SPREAD_DECOY_LANDMARKS, "n_decoys": 3},
        "static landmarks at the paper's positions plus 3 moving decoy landmarks",
    ),
    Variant("Tag-v0", "tag", {}, "3 pursuers, 2 obstacles, 1 scripted evader; fully O(2)-symmetric"),
    Variant(
        "TagBias-v0", "tag", {"obs_bias": (0.3, 0.0)}, "obstacles and evader observed shifted by +0.3 in x"
    ),
    Variant("TagSafety-v0", "tag", {"safety_penalty": -15.0}, "-15 per pursuer per step inside x > 0, y > 0"),
    Variant(
        "TagDecoy-v0",
        "tag",
        {"objective_positions": TAG_DECOY_EVADER, "n_decoys": 1},
        "static evader at (0.75, 0.75) plus 1 moving decoy evader",
    ),
)

_BY_ID: dict[str, Variant] = {variant.env_id: variant for variant in VARIANTS}
if tuple(_BY_ID) != MPE_IDS:
    raise RuntimeError(f"the variant table {tuple(_BY_ID)} and the MPE family {MPE_IDS} disagree")


def get_variant(env_id: str) -> Variant:
    """Look up the row of ``env_id``.

    :raises ValueError: for an unknown ID, listing the valid IDs and the closest match.
    """
    if env_id in _BY_ID:
        return _BY_ID[env_id]
    raise unknown_id_error(env_id, MPE_IDS, "MPE ID")


def default_config(env_id: str) -> dict[str, Any]:
    """The complete keyword-argument set of ``env_id`` with the paper's values (a fresh copy)."""
    variant = get_variant(env_id)
    config = copy.deepcopy(BASE_DEFAULTS[variant.base])
    config.update(copy.deepcopy(dict(variant.overrides)))
    return config


def make_config(env_id: str, **kwargs: Any) -> dict[str, Any]:
    """The configuration of ``env_id`` with ``kwargs`` applied on top of its defaults, validated.

    :raises TypeError: for a keyword argument the base scenario does not have, naming the valid ones.
    :raises ValueError: for a value of the wrong shape or range.
    """
    config = default_config(env_id)
    unknown = sorted(set(kwargs) - set(config))
    if unknown:
        suggestions = {name: difflib.get_close_matches(name, list(config), n=1) for name in unknown}
        hints = "".join(
            f" ({name!r}: did you mean {match[0]!r}?)" for name, match in suggestions.items() if match
        )
        raise TypeError(
            f"{env_id} got unknown keyword argument(s) {unknown}.{hints} "
            f"Valid keyword arguments: {', '.join(sorted(config))}."
        )
    config.update(kwargs)
    _validate(env_id, get_variant(env_id).base, config)
    return config


def n_objectives(base: str, config: Mapping[str, Any]) -> int:
    """Number of real objectives: the landmarks of spread (one per agent), the evader of tag."""
    return int(config["n_agents"]) if base == "spread" else 1


def _validate(env_id: str, base: str, config: dict[str, Any]) -> None:
    """Check shapes and ranges and normalise tuples in place, with errors naming the kwarg."""

    def fail(name: str, message: str) -> None:
        raise ValueError(f"{env_id}: {name}={config[name]!r} {message}")

    for name in ("n_agents", "max_cycles", "n_decoys") + (("n_obstacles",) if base == "tag" else ()):
        value = config[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            fail(name, "must be an integer")
        minimum = 1 if name in ("n_agents", "max_cycles") else 0
        if value < minimum:
            fail(name, f"must be >= {minimum}")
        config[name] = int(value)
    bias = np.asarray(config["obs_bias"], dtype=np.float64)
    if bias.shape != (2,) or not np.all(np.isfinite(bias)):
        fail("obs_bias", "must be two finite numbers (dx, dy)")
    config["obs_bias"] = (float(bias[0]), float(bias[1]))
    if not np.isfinite(config["safety_penalty"]):
        fail("safety_penalty", "must be finite")
    config["safety_penalty"] = float(config["safety_penalty"])
    region = np.asarray(config["safety_region"], dtype=np.float64)
    if (
        region.shape != (4,)
        or np.any(np.isnan(region))
        or not (region[0] < region[2] and region[1] < region[3])
    ):
        fail("safety_region", "must be (x_min, y_min, x_max, y_max) with x_min < x_max and y_min < y_max")
    config["safety_region"] = tuple(float(v) for v in region)
    config["spawn_outside_region"] = bool(config["spawn_outside_region"])
    if config["objective_positions"] is not None:
        positions = np.asarray(config["objective_positions"], dtype=np.float64)
        expected = (n_objectives(base, config), 2)
        if positions.shape != expected or not np.all(np.isfinite(positions)):
            fail("objective_positions", f"must be finite with shape {expected} for {base} (or None)")
        config["objective_positions"] = tuple((float(x), float(y)) for x, y in positions)
    for name in ("decoy_force_std", "decoy_max_speed", "decoy_bound"):
        if not (np.isfinite(config[name]) and config[name] >= 0):
            fail(name, "must be a finite number >= 0")
        config[name] = float(config[name])
    if config["decoy_bound"] <= 0:
        fail("decoy_bound", "must be > 0")
    if base == "spread" and not 0.0 <= config["local_ratio"] <= 1.0:
        fail("local_ratio", "must lie in [0, 1]")
    if base == "tag":
        for name in ("evader_force_scale", "evader_force_norm", "evader_repulsion", "evader_repulsion_cap"):
            if not (np.isfinite(config[name]) and config[name] >= 0):
                fail(name, "must be a finite number >= 0")
            config[name] = float(config[name])
        if not np.isfinite(config["evader_centre_weight"]):
            fail("evader_centre_weight", "must be finite")
        config["evader_centre_weight"] = float(config["evader_centre_weight"])
