"""The zoo YAML files ``zoo_configs/<model>.yml``, written from one source of their hyperparameters.

rl-baselines3-zoo reads one plain YAML file per run, keyed by Gymnasium ID, so each model with a
zoo YAML of its own (:data:`sb3_penguin.registry.ZOO_MODELS`) keeps its file. The files share
every hyperparameter and differ only in what the registry's row says of the model: the name in
their header (:attr:`~sb3_penguin.registry.Model.zoo_title`), their ``policy``
(:attr:`~sb3_penguin.registry.Model.policy`) and their ``policy_kwargs`` (the graph models' or,
for a model without a graph network, SB3's MLP's). :data:`TEMPLATE` holds what they share and
:func:`render` fills in one model. Change a hyperparameter here, then write the files::

    python -m sb3_penguin.experiments.zoo_yaml           # or: make zoo-configs
    python -m sb3_penguin.experiments.zoo_yaml --check   # exit 1 if a file differs from its rendering

``tests/test_zoo_configs.py`` renders every file in memory and compares it with the committed one.
"""

from __future__ import annotations

import argparse
import string
import sys
from pathlib import Path

from sb3_penguin.experiments.provenance import REPOSITORY
from sb3_penguin.registry import MODELS, ZOO_MODELS

#: The folder of the committed files (at the top level of a checkout, as rl-zoo users expect).
ZOO_CONFIGS = REPOSITORY / "zoo_configs"
#: ``policy_kwargs`` of the graph models: their message, node and value MLPs are 2 x 32.
GRAPH_POLICY_KWARGS = "dict(n_layers=2, hidden_dim=32)"
#: ``policy_kwargs`` of a model without a graph network (SB3's ``MultiInputPolicy``): 2 x 32.
MLP_POLICY_KWARGS = "dict(net_arch=[32, 32])"

#: Every file, with ``${title}``, ``${name}``, ``${policy}`` and ``${policy_kwargs}`` to fill in.
TEMPLATE = string.Template(
    r"""# rl-baselines3-zoo hyperparameters for ${title}, keyed by Gymnasium ID.
#
# MPE entries encode the paper's Table "hyperparameters for MPE": train batch 2000, minibatch
# 1000, clip 0.2, lr 3e-4, 10 SGD iterations, gamma 0.99, lambda 0.95; all MLPs 2 x 32.
# SB3 counts samples per VecEnv slot, and make_vec_env gives one slot per agent: 8 copies x 3
# agents = 24 slots. 2000 is not a multiple of 3, so the closest exact split is 24 x 83 = 1992
# samples per update in 2 equal minibatches of 996 (20 gradient steps per update, as in the
# paper's 2000 / 1000 x 10). n_timesteps (agent-steps) is our default budget, not the paper's.
# Run with: python -m rl_zoo3.train --algo ppo --env SpreadBias-v0 --gym-packages penguin_envs \
#             --conf-file zoo_configs/${name}.yml
.mpe: &mpe
  policy: ${policy}
  n_timesteps: !!float 2e6
  n_envs: 8
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  max_grad_norm: .inf  # RLlib's grad_clip=None, the paper's PPO (SB3's default 0.5: docs/training.md)
  vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
  callback: penguin_envs.zoo.TeamEvaluation
  policy_kwargs: "${policy_kwargs}"

Spread-v0: *mpe
SpreadBias-v0: *mpe
SpreadSafety-v0: *mpe
SpreadDecoy-v0: *mpe
Tag-v0: *mpe
TagBias-v0: *mpe
TagSafety-v0: *mpe
TagDecoy-v0: *mpe

# Highway entries encode the paper's Table "PPO Common Hyperparameters for Highway-env": train
# batch EpisodeLength * 16, minibatch EpisodeLength * 4, clip 0.2, lr 4.5e-4, 10 SGD iterations,
# gamma 0.99, lambda 0.95. EpisodeLength is the env's episode length in policy steps,
# ceil(duration * policy_frequency) with highway-env's own durations:
#   Racetrack-v0:  EpisodeLength = 1500 (300 s at 5 Hz) -> 24000 agent-steps per update, minibatch 6000
#   Roundabout-v0: EpisodeLength = 11 (11 s at 1 Hz)    ->   176 agent-steps per update, minibatch 44
# 8 copies x 2 controlled vehicles (env_kwargs) = 16 slots, so n_steps = EpisodeLength gives
# exactly EpisodeLength * 16 agent-steps per update, in 4 minibatches of EpisodeLength * 4.
# Run with: python -m rl_zoo3.train --algo ppo --env Roundabout-v0 --gym-packages penguin_envs \
#             --conf-file zoo_configs/${name}.yml
.highway: &highway
  policy: ${policy}
  n_envs: 8
  n_epochs: 10
  learning_rate: !!float 4.5e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  max_grad_norm: .inf  # RLlib's grad_clip=None, the paper's PPO (SB3's default 0.5: docs/training.md)
  vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
  callback: penguin_envs.zoo.TeamEvaluation
  env_kwargs:
    controlled_vehicles: 2
  policy_kwargs: "${policy_kwargs}"

Racetrack-v0:
  <<: *highway
  n_timesteps: !!float 1e6
  n_steps: 1500
  batch_size: 6000

Roundabout-v0:
  <<: *highway
  n_timesteps: !!float 2e5
  n_steps: 11
  batch_size: 44
"""
)


def render(model: str) -> str:
    """The text of ``zoo_configs/<model>.yml``.

    :param model: one of :data:`sb3_penguin.registry.ZOO_MODELS`.
    :raises ValueError: for another name.
    """
    if model not in ZOO_MODELS:
        raise ValueError(f"no zoo YAML for {model!r}; the models with one are {list(ZOO_MODELS)}")
    row = MODELS[model]
    return TEMPLATE.substitute(
        title=row.zoo_title or f"{row.label} (PPO)",
        name=model,
        policy=row.policy,
        policy_kwargs=GRAPH_POLICY_KWARGS if row.network is not None else MLP_POLICY_KWARGS,
    )


def stale(config_dir: Path = ZOO_CONFIGS) -> list[str]:
    """The files of ``config_dir`` that are missing or differ from :func:`render` (file names)."""
    return [
        f"{model}.yml"
        for model in ZOO_MODELS
        if not (Path(config_dir) / f"{model}.yml").is_file()
        or (Path(config_dir) / f"{model}.yml").read_text() != render(model)
    ]


def write(config_dir: Path = ZOO_CONFIGS) -> list[Path]:
    """Write every model's file into ``config_dir``; returns the paths whose text changed."""
    changed = []
    for model in ZOO_MODELS:
        path = Path(config_dir) / f"{model}.yml"
        text = render(model)
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
            changed.append(path)
    return changed


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: write the files, or with ``--check`` only compare them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ZOO_CONFIGS, help="the folder of the files")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file differs")
    args = parser.parse_args(argv)
    if args.check:
        differ = stale(args.out)
        for name in differ:
            print(
                f"{args.out / name} differs from its rendering: run python -m sb3_penguin.experiments.zoo_yaml"
            )
        return 1 if differ else 0
    for path in write(args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
