"""rl-zoo's ``rl_zoo3.train`` with :class:`sb3_penguin.ppo.RLlibPPO` registered as ``rllib_ppo``.

Example::

    python -m sb3_penguin.experiments.zoo_train --algo rllib_ppo --env SpreadBias-v0 \\
        --gym-packages penguin_envs --conf-file zoo_configs/penguin.yml

Every argument is rl-zoo's own. rl-zoo builds ``--algo``'s choices and its models from
``rl_zoo3.utils.ALGOS``; a ``--conf-file`` is keyed by env ID only, so the same YAML serves
``ppo`` and ``rllib_ppo``. Runs are saved under ``<log folder>/rllib_ppo/``.
"""

from __future__ import annotations


def register() -> None:
    """Add ``rllib_ppo`` to rl-zoo's algorithms."""
    from rl_zoo3.utils import ALGOS

    from sb3_penguin.ppo import RLlibPPO

    ALGOS["rllib_ppo"] = RLlibPPO


def main() -> None:
    """Register ``rllib_ppo`` and run ``rl_zoo3.train`` on the command line's arguments."""
    from rl_zoo3.train import train

    register()
    train()


if __name__ == "__main__":
    main()
