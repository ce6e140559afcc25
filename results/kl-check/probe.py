"""Replay the first update that moved a policy far, one optimizer step, and find what moved it.

Trains ``--env``/``--policy``/``--seed`` as the medium grid does (the zoo YAML, one thread; training
is deterministic) up to update ``--update``, then does only that update's first optimizer step
(SB3's early stop with a tiny ``target_kl`` stops PPO after exactly one minibatch step). On the
whole rollout it then reports the samples whose log-probability ratio moved most, their
observations, and which parameter tensor's step alone moves them most (every other tensor kept at
its value before the step). Prints Markdown. Usage:

    python results/kl-check/probe.py --env SpreadSafety-v0 --policy penguin --seed 1 --update 21
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import tempfile
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3 import PPO

from sb3_penguin.experiments import train as train_module
from sb3_penguin.experiments.run_config import RunConfig

builtins_print = print


class Probed(Exception):
    """Raised once the probe has printed its report, to end training."""


def ratios(model: PPO, data) -> np.ndarray:
    with th.no_grad():
        _, log_prob, _ = model.policy.evaluate_actions(data.observations, data.actions)
    return (log_prob - data.old_log_prob).numpy()


def action_means(model: PPO, data) -> np.ndarray:
    with th.no_grad():
        return model.policy.get_distribution(data.observations).distribution.mean.numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SpreadSafety-v0")
    parser.add_argument("--policy", default="penguin")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--update", type=int, default=21, help="1-based index of the update to replay")
    parser.add_argument("--top", type=int, default=5, help="samples to show")
    args = parser.parse_args()

    original_train = PPO.train
    calls = {"n": 0}
    report: list[str] = []

    def print(line: str = "") -> None:  # noqa: A001 - the report is printed once training has ended
        report.append(line)

    def probed_train(model: PPO) -> None:
        calls["n"] += 1
        if calls["n"] < args.update:
            return original_train(model)
        before = copy.deepcopy(model.policy.state_dict())
        model.target_kl = 1e-12  # stop at the second minibatch: one optimizer step
        original_train(model)
        after = copy.deepcopy(model.policy.state_dict())
        data = next(model.rollout_buffer.get(batch_size=None))
        log_ratio = ratios(model, data)
        means_after = action_means(model, data)
        model.policy.load_state_dict(before)
        means_before = action_means(model, data)
        order = np.argsort(-np.abs(log_ratio))[: args.top]
        std = (
            float(th.exp(model.policy.log_std.detach()).mean())
            if hasattr(model.policy, "log_std")
            else float("nan")
        )
        print(f"# One optimizer step of update {args.update}: {args.env}, {args.policy}, seed {args.seed}\n")
        print(
            f"Rollout of {log_ratio.size} samples; after the step |log ratio| has median "
            f"{np.median(np.abs(log_ratio)):.2g} and maximum {np.abs(log_ratio).max():.3g}; "
            f"SB3's approx_kl over the rollout: {np.mean(np.expm1(log_ratio) - log_ratio):.3g}. "
            f"Policy std (mean over action dims): {std:.3f}.\n"
        )
        print("| sample | log ratio | action mean before | after | max abs position in the observation |")
        print("|---|---|---|---|---|")
        positions = data.observations["positions"].numpy()
        for i in order:
            print(
                f"| {i} | {log_ratio[i]:.3g} | {np.array2string(means_before[i], precision=3)} | "
                f"{np.array2string(means_after[i], precision=3)} | {np.abs(positions[i]).max():.3g} |"
            )
        print(
            "\nEach parameter tensor's step alone (every other tensor at its value before the step): "
            "the largest |log ratio| it gives over the rollout, the 8 largest:\n"
        )
        effects = []
        for name in before:
            if not th.is_floating_point(before[name]) or th.equal(before[name], after[name]):
                continue
            state = dict(before)
            state[name] = after[name]
            model.policy.load_state_dict(state)
            step = (after[name] - before[name]).abs().max().item()
            effects.append(
                (float(np.abs(ratios(model, data)).max()), name, step, before[name].abs().max().item())
            )
        print("| parameter | largest abs log ratio | largest abs step | largest abs value before |")
        print("|---|---|---|---|")
        for effect, name, step, value in sorted(effects, reverse=True)[:8]:
            print(f"| `{name}` | {effect:.3g} | {step:.2g} | {value:.3g} |")
        raise Probed

    PPO.train = probed_train
    with tempfile.TemporaryDirectory() as log_root, contextlib.redirect_stdout(io.StringIO()):
        try:
            config = RunConfig.resolve(
                env_id=args.env, policy=args.policy, seed=args.seed, steps=10**7, threads=1
            )
            train_module.train(config=config, log_root=Path(log_root), progress_bar=False, verbose=0)
        except Probed:
            pass
    if not report:
        raise SystemExit(f"training ended before update {args.update}")
    builtins_print("\n".join(report))


if __name__ == "__main__":
    main()
