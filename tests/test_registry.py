"""The model registry (:mod:`sb3_penguin.registry`): every row builds, and no other module lists the models."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
import yaml
from conftest import ROOT
from stable_baselines3 import PPO

from sb3_penguin import registry
from sb3_penguin.experiments.reproduce.runner import import_symmetry_score
from sb3_penguin.experiments.run_config import POLICY_CHOICES, resolve_class
from sb3_penguin.networks import MODEL_CONFIGS, GraphNetwork, network_config
from sb3_penguin.policies import POLICIES, GraphActorCriticPolicy

CONFIG_DIR = ROOT / "zoo_configs"
#: The source trees that must read the model list from the registry.
SOURCE_DIRS = ("sb3_penguin", "penguin_envs")
#: Modules allowed to spell out several model names, and why.
ALLOWED = {
    # The table itself.
    Path("sb3_penguin/registry.py"),
    # SCREEN and its setting groups name particular runs of the committed grid (env, model,
    # seed), a record of what was screened, not the list of models.
    Path("sb3_penguin/experiments/stability.py"),
    # Likewise the KL check's CELLS: the committed cells it trained again.
    Path("sb3_penguin/experiments/kl_check.py"),
}
#: Names in one literal that make it a list of models.
MIN_NAMES = 3


def resolve_policy(path: str) -> type:
    """The class of a zoo YAML's ``policy``: a dotted class path, or an SB3 alias."""
    return resolve_class(path) if "." in path else PPO.policy_aliases[path]


def model_name_lists(source: str, names: set[str]) -> list[tuple[int, list[str]]]:
    """``(line, names)`` of every tuple, list or set literal, or dict's keys, holding at least
    :data:`MIN_NAMES` of ``names`` as string constants."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            elements = node.elts
        elif isinstance(node, ast.Dict):
            elements = [key for key in node.keys if key is not None]
        else:
            continue
        named = sorted(
            {e.value for e in elements if isinstance(e, ast.Constant) and isinstance(e.value, str)} & names
        )
        if len(named) >= MIN_NAMES:
            found.append((node.lineno, named))
    return found


@pytest.mark.parametrize("row", registry.ROWS, ids=lambda row: row.name)
def test_every_row_builds(row: registry.Model) -> None:
    policy = resolve_policy(row.policy)
    if row.role == "variant":
        assert not registry.MODELS[row.base].base and row.policy == registry.MODELS[row.base].policy
        assert row.network is None and row.throughput is None and row.policy_kwargs
        overrides = import_symmetry_score(dict(row.policy_kwargs))
    else:
        assert not row.base and not row.policy_kwargs and row.throughput is not None and row.throughput > 0
        overrides = {}
    trained = registry.MODELS[row.zoo]
    if trained.network is None:
        assert row.name not in MODEL_CONFIGS and not issubclass(policy, GraphActorCriticPolicy)
    else:
        assert issubclass(policy, GraphActorCriticPolicy) and policy.default_model_name == trained.name
        kwargs = network_config(trained.name, **overrides)
        assert kwargs.items() >= {**trained.network, **overrides}.items()
        assert len(GraphNetwork(4, 1, **kwargs).layers) == kwargs["n_layers"]
    path = CONFIG_DIR / f"{row.zoo}.yml"
    assert path.is_file(), f"{row.name} trains with {path}, which is missing"
    table = yaml.safe_load(path.read_text())
    assert table and {entry["policy"] for entry in table.values()} == {row.policy}


def test_rows_are_distinct_and_their_roles_known() -> None:
    assert len(registry.MODELS) == len(registry.ROWS)
    assert len({row.label for row in registry.ROWS}) == len(registry.ROWS)
    assert len({row.color for row in registry.ROWS}) == len(registry.ROWS)
    assert {row.role for row in registry.ROWS} == set(registry.ROLES)
    with pytest.raises(ValueError, match="unknown roles"):
        registry.names("graphs")  # type: ignore[arg-type]


def test_the_derived_tables_are_the_registrys() -> None:
    assert set(MODEL_CONFIGS) == set(POLICIES) == set(registry.NETWORK_MODELS)
    assert {name: dict(registry.MODELS[name].network or {}) for name in MODEL_CONFIGS} == MODEL_CONFIGS
    assert POLICY_CHOICES == registry.ZOO_MODELS
    assert sorted(path.stem for path in CONFIG_DIR.glob("*.yml")) == sorted(registry.ZOO_MODELS)
    assert registry.MODELS[registry.HAND_ALPHA_MODEL].role == "variant"


def test_the_registry_imports_only_the_standard_library() -> None:
    """Plain data: :mod:`sb3_penguin.networks` and :mod:`sb3_penguin.policies` import it, so it
    may import nothing of the package, nor torch."""
    tree = ast.parse((ROOT / "sb3_penguin" / "registry.py").read_text())
    modules = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    modules |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert {module.split(".")[0] for module in modules} <= sys.stdlib_module_names | {"__future__"}


def test_the_scanner_flags_a_list_of_model_names() -> None:
    names = set(registry.MODELS)
    snippet = (
        'MODELS = ("penguin", "e2gn2", "gnn")\n'
        'COLORS = {"penguin": "tab:red", "e2gn2": "tab:blue", "gnn": "tab:orange"}\n'
        'PAIR = ["penguin", "e2gn2"]\n'
        'OTHER = ("penguin", "e2gn2", "Spread-v0", None)\n'
    )
    assert model_name_lists(snippet, names) == [
        (1, ["e2gn2", "gnn", "penguin"]),
        (2, ["e2gn2", "gnn", "penguin"]),
    ]


def test_no_other_module_lists_the_models() -> None:
    names = set(registry.MODELS)
    offenders = []
    for directory in SOURCE_DIRS:
        for path in sorted((ROOT / directory).rglob("*.py")):
            relative = path.relative_to(ROOT)
            if relative in ALLOWED:
                continue
            offenders += [
                f"{relative}:{line}: {found}" for line, found in model_name_lists(path.read_text(), names)
            ]
    assert not offenders, "read these model lists from sb3_penguin.registry:\n" + "\n".join(offenders)
