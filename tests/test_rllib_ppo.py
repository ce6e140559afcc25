"""RLlibPPO (RLlib's PPO loss) against an independent re-implementation, and its train/zoo entry points."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from conftest import ROOT
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import kl_divergence as sb3_kl_divergence
from stable_baselines3.common.distributions import make_proba_distribution
from stable_baselines3.common.env_util import make_vec_env

import penguin_envs
from sb3_penguin import ppo as ppo_module
from sb3_penguin.experiments.run_config import RunConfig, algo_keys, check_algo_keys
from sb3_penguin.experiments.train import main
from sb3_penguin.ppo import RLlibPPO, next_kl_coeff

#: float32 against the float64 reference
RTOL, ATOL = 1e-5, 1e-6
ENVS = ("Pendulum-v1", "CartPole-v1")  # diagonal Gaussian and categorical actions


def collect(model: RLlibPPO) -> None:
    """Fill the rollout buffer once, without training."""
    _, callback = model._setup_learn(model.n_steps * model.n_envs)
    callback.on_training_start(locals(), globals())
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)


def flat(array: np.ndarray) -> th.Tensor:
    """A rollout column ``(n_steps, n_envs, ...)`` in the buffer's flat order (env by env), float64."""
    array = np.asarray(array)
    return th.as_tensor(array.swapaxes(0, 1).reshape(-1, *array.shape[2:]), dtype=th.float64)


def perturb(policy: th.nn.Module, scale: float, seed: int = 1) -> None:
    """Move every parameter, so that the policy differs from the one that collected the rollout."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for parameter in policy.parameters():
            parameter.add_(scale * th.randn(parameter.shape, generator=generator))


def make_model(env_id: str, **kwargs) -> RLlibPPO:
    options = {"n_steps": 8, "batch_size": 8, "n_epochs": 1, "ent_coef": 0.01, "seed": 0, **kwargs}
    return RLlibPPO("MlpPolicy", make_vec_env(env_id, n_envs=2, seed=0), **options)


Parameters = dict[str, th.Tensor]


def float64_parameters(policy: th.nn.Module) -> Parameters:
    """The policy's parameters as float64 leaves, by name (in ``policy.parameters()`` order)."""
    return {name: p.detach().double().requires_grad_() for name, p in policy.named_parameters()}


def call(policy: th.nn.Module, parameters: Parameters, name: str, x: th.Tensor) -> th.Tensor:
    """The submodule ``name`` of ``policy`` applied to ``x`` with ``parameters`` instead of its own."""
    own = {
        key.removeprefix(name + "."): value for key, value in parameters.items() if key.startswith(name + ".")
    }
    return th.func.functional_call(policy.get_submodule(name), own, (x,))


class Reference(NamedTuple):
    total: th.Tensor
    kl: th.Tensor
    grads: list[th.Tensor]


def reference_loss(
    model: RLlibPPO,
    parameters: Parameters,
    old_parameters: Parameters,
    raw: dict[str, th.Tensor],
    indices: th.Tensor,
    clip_range: float,
    variant: str = "rllib",
) -> Reference:
    """RLlib's PPO loss on the minibatch ``indices`` of the MLP policy, written out in float64,
    its mean KL(old || new) and its gradients.

    ``variant`` names a wrong formula for the negative controls: ``"unclamped"`` value error,
    ``"minibatch_advantages"`` (standardised per minibatch), ``"approx_kl"`` (SB3's estimate),
    ``"reversed_kl"`` (KL(new || old)).
    """
    policy = model.policy
    obs, actions = raw["observations"][indices], raw["actions"][indices]
    old_log_prob, returns = raw["log_probs"][indices], raw["returns"][indices]
    advantages = raw["advantages"]
    if variant == "minibatch_advantages":
        advantages = advantages[indices]
    advantages = (advantages - advantages.mean()) / max(1e-4, advantages.std(unbiased=False).item())
    if variant != "minibatch_advantages":
        advantages = advantages[indices]

    def actor(params: Parameters) -> th.Tensor:
        return call(policy, params, "action_net", call(policy, params, "mlp_extractor.policy_net", obs))

    if isinstance(model.action_space, gym.spaces.Box):
        mean, log_std = actor(parameters), parameters["log_std"]
        old_mean, old_log_std = actor(old_parameters), old_parameters["log_std"]
        std, old_std = log_std.exp(), old_log_std.exp()
        log_prob = (-0.5 * ((actions - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(1)
        entropy = (0.5 + 0.5 * math.log(2 * math.pi) + log_std).sum() * th.ones(len(obs), dtype=th.float64)
        kl = (log_std - old_log_std + (old_std**2 + (old_mean - mean) ** 2) / (2 * std**2) - 0.5).sum(1)
        reversed_kl = (
            old_log_std - log_std + (std**2 + (old_mean - mean) ** 2) / (2 * old_std**2) - 0.5
        ).sum(1)
    else:
        log_p = th.log_softmax(actor(parameters), dim=1)
        old_log_p = th.log_softmax(actor(old_parameters), dim=1)
        log_prob = log_p.gather(1, actions.long().reshape(-1, 1)).flatten()
        entropy = -(log_p.exp() * log_p).sum(1)
        kl = (old_log_p.exp() * (old_log_p - log_p)).sum(1)
        reversed_kl = (log_p.exp() * (log_p - old_log_p)).sum(1)
    values = call(policy, parameters, "value_net", call(policy, parameters, "mlp_extractor.value_net", obs))

    ratio = th.exp(log_prob - old_log_prob)
    clipped = th.clamp(ratio, 1 - clip_range, 1 + clip_range)
    policy_loss = -th.min(advantages * ratio, advantages * clipped).mean()
    squared_error = (values.flatten() - returns) ** 2
    if variant == "unclamped":
        value_loss = squared_error.mean()
    else:
        value_loss = th.clamp(squared_error, max=model.vf_clip_param).mean()
    if variant == "approx_kl":
        mean_kl = ((ratio - 1) - th.log(ratio)).mean()
    elif variant == "reversed_kl":
        mean_kl = reversed_kl.mean()
    else:
        mean_kl = kl.mean()
    total = (
        policy_loss + model.vf_coef * value_loss - model.ent_coef * entropy.mean() + model.kl_coeff * mean_kl
    )
    grads = th.autograd.grad(total, list(parameters.values()))
    return Reference(total.detach(), mean_kl.detach(), [grad.detach() for grad in grads])


def raw_rollout(model: RLlibPPO) -> dict[str, th.Tensor]:
    """The buffer's columns before RLlibPPO touches them, flat, float64."""
    buffer = model.rollout_buffer
    names = ("observations", "actions", "log_probs", "advantages", "returns")
    raw = {name: flat(getattr(buffer, name)) for name in names}
    raw["log_probs"], raw["advantages"], raw["returns"] = (
        raw[name].flatten() for name in ("log_probs", "advantages", "returns")
    )
    return raw


def prepared_batch(env_id: str) -> tuple[RLlibPPO, Parameters, dict[str, th.Tensor], list[th.Tensor]]:
    """A model after one rollout, the parameters of the policy that collected it, the raw rollout
    and the class's old-distribution parameters; the model's policy then moved away, with
    ``vf_clip_param`` at the median squared value error (half of the samples clamped)."""
    model = make_model(env_id)
    collect(model)
    raw = raw_rollout(model)
    old_policy = float64_parameters(model.policy)
    model.standardize_advantages()
    old_parameters = model.old_distribution_parameters()
    perturb(model.policy, 0.3)
    with th.no_grad():
        values = model.policy.predict_values(raw["observations"].float()).double().flatten()
    model.vf_clip_param = ((values - raw["returns"]) ** 2).median().item()
    return model, old_policy, raw, old_parameters


@pytest.mark.parametrize(
    ("space", "width"),
    [
        (gym.spaces.Box(-1, 1, (2,)), 2),
        (gym.spaces.Discrete(3), 3),
        (gym.spaces.MultiDiscrete([2, 3]), 5),
        (gym.spaces.MultiBinary(3), 3),
    ],
    ids=["box", "discrete", "multidiscrete", "multibinary"],
)
def test_kl_from_parameters_is_sb3s_kl(space: gym.spaces.Space, width: int) -> None:
    """The KL from stored parameters against SB3's kl_divergence of the two distributions."""
    generator = th.Generator().manual_seed(0)
    distributions = []
    for _ in range(2):
        distribution = make_proba_distribution(space)
        inputs = th.randn(5, width, generator=generator)
        if isinstance(space, gym.spaces.Box):
            distribution.proba_distribution(inputs, 0.3 * th.randn(width, generator=generator))
        else:
            distribution.proba_distribution(inputs)
        distributions.append(distribution)
    old, new = distributions
    expected = sb3_kl_divergence(old, new)
    expected = expected.sum(1) if expected.dim() == 2 else expected
    th.testing.assert_close(ppo_module.kl_divergence(ppo_module.distribution_parameters(old), new), expected)
    assert th.all(expected > 0)


@pytest.mark.parametrize("env_id", ENVS)
def test_old_distribution_parameters_are_the_rollouts(env_id: str) -> None:
    """The stored old distribution gives each sample the log-probability it was collected with."""
    model = make_model(env_id)
    collect(model)
    old_parameters = model.old_distribution_parameters()
    for rollout_data in model.rollout_buffer.get(model.batch_size):
        rows = [p[rollout_data.indices] for p in old_parameters]
        if env_id == "Pendulum-v1":
            log_prob = th.distributions.Normal(*rows).log_prob(rollout_data.actions).sum(1)
        else:
            log_prob = th.distributions.Categorical(logits=rows[0]).log_prob(rollout_data.actions.flatten())
        th.testing.assert_close(log_prob, rollout_data.old_log_prob, rtol=1e-5, atol=1e-6)


def test_old_distribution_parameters_of_a_graph_policy_are_the_rollouts() -> None:
    """The same on a penguin env, a Dict observation (IndexedDictRolloutBuffer) and a graph policy."""
    import sb3_penguin  # noqa: F401 - registers the policy aliases

    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    model = RLlibPPO("GNNPolicy", env, n_steps=4, batch_size=6, n_epochs=1, seed=0)
    assert isinstance(model.rollout_buffer, ppo_module.IndexedDictRolloutBuffer)
    collect(model)
    mean, std = model.old_distribution_parameters()
    for rollout_data in model.rollout_buffer.get(model.batch_size):
        normal = th.distributions.Normal(mean[rollout_data.indices], std[rollout_data.indices])
        log_prob = normal.log_prob(rollout_data.actions).sum(1)
        th.testing.assert_close(log_prob, rollout_data.old_log_prob, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("env_id", ENVS)
def test_loss_and_gradients_match_the_reference(env_id: str) -> None:
    model, old_policy, raw, old_parameters = prepared_batch(env_id)
    clip_range = 0.2
    n_minibatches = 0
    for rollout_data in model.rollout_buffer.get(model.batch_size):
        n_minibatches += 1
        model.policy.zero_grad()
        parts = model.loss(rollout_data, [p[rollout_data.indices] for p in old_parameters], clip_range)
        parts.total.backward()
        reference = reference_loss(
            model, float64_parameters(model.policy), old_policy, raw, rollout_data.indices, clip_range
        )
        th.testing.assert_close(parts.total.double(), reference.total, rtol=RTOL, atol=ATOL)
        th.testing.assert_close(parts.kl.double(), reference.kl, rtol=RTOL, atol=ATOL)
        for parameter, grad in zip(model.policy.parameters(), reference.grads):
            th.testing.assert_close(parameter.grad.double(), grad, rtol=RTOL, atol=ATOL)
        # the batch exercises every term: a KL, clipped ratios and clamped value errors
        assert parts.kl.item() > 1e-3 and parts.clip_fraction.item() > 0
        assert 0 < parts.vf_clipped_fraction.item() < 1
        assert parts.value_loss_unclipped.item() > parts.value_loss.item()
    assert n_minibatches == 2


@pytest.mark.parametrize("variant", ["unclamped", "minibatch_advantages", "approx_kl", "reversed_kl"])
@pytest.mark.parametrize("env_id", ENVS)
def test_wrong_formulas_disagree(env_id: str, variant: str) -> None:
    """Negative controls: each wrong formula misses the class's loss or gradients by far more than
    the tolerance that the right one meets."""
    model, old_policy, raw, old_parameters = prepared_batch(env_id)
    rollout_data = next(model.rollout_buffer.get(model.batch_size))
    model.policy.zero_grad()
    parts = model.loss(rollout_data, [p[rollout_data.indices] for p in old_parameters], 0.2)
    parts.total.backward()
    total, _, grads = reference_loss(
        model, float64_parameters(model.policy), old_policy, raw, rollout_data.indices, 0.2, variant
    )
    ours = th.cat(
        [parts.total.double().reshape(1)] + [p.grad.double().flatten() for p in model.policy.parameters()]
    )
    wrong = th.cat([total.reshape(1)] + [g.flatten() for g in grads])
    # misses by more than 10 times the tolerance of the right formula
    miss = ((ours - wrong).abs() / (ATOL + RTOL * wrong.abs())).max().item()
    assert miss > 10, miss


@pytest.mark.parametrize(("env_id", "lr"), [("Pendulum-v1", 0.5), ("CartPole-v1", 5.0)])
def test_train_takes_the_reference_sgd_steps(env_id: str, lr: float) -> None:
    """train(): two epochs of one minibatch with SGD are two steps down the reference gradient (the
    second with a KL to the rollout's policy), then kl_coeff adapts to their mean KL."""
    model = make_model(
        env_id, batch_size=16, n_epochs=2, learning_rate=lr, policy_kwargs={"optimizer_class": th.optim.SGD}
    )
    collect(model)
    raw = raw_rollout(model)
    old_policy = float64_parameters(model.policy)
    expected = float64_parameters(model.policy)
    step_kls = []
    for _ in range(2):
        reference = reference_loss(model, expected, old_policy, raw, th.arange(16), 0.2)
        step_kls.append(reference.kl.item())
        with th.no_grad():
            for parameter, grad in zip(expected.values(), reference.grads):
                parameter.sub_(lr * grad)
    model.train()
    for parameter, reference in zip(model.policy.parameters(), expected.values()):
        th.testing.assert_close(parameter.double(), reference, rtol=RTOL, atol=ATOL)
    # each minibatch's KL is taken before its step: 0 for the first, then the first step's
    assert step_kls[0] == 0 and step_kls[1] > 1e-3
    mean_kl = np.mean(step_kls)
    assert model.logger.name_to_value["train/mean_kl"] == pytest.approx(mean_kl, rel=1e-3, abs=1e-9)
    assert model.logger.name_to_value["train/kl_coeff"] == 0.2
    assert model.kl_coeff == next_kl_coeff(0.2, model.logger.name_to_value["train/mean_kl"], 0.01)


@pytest.mark.parametrize("env_id", ENVS)
def test_clamped_samples_give_no_value_gradient(env_id: str) -> None:
    model, _, _, old_parameters = prepared_batch(env_id)
    buffer = model.rollout_buffer  # flat: old_distribution_parameters went through it
    with th.no_grad():
        values = model.policy.predict_values(buffer.to_torch(buffer.observations)).flatten()
    squared_error = (values - buffer.to_torch(buffer.returns).flatten()) ** 2
    above = th.nonzero(squared_error > model.vf_clip_param).flatten().numpy()
    below = th.nonzero(squared_error < model.vf_clip_param).flatten().numpy()
    assert len(above) and len(below)
    value_parameters = list(model.policy.value_net.parameters()) + list(
        model.policy.mlp_extractor.value_net.parameters()
    )
    for inds, zero in ((above, True), (below, False)):
        rollout_data = buffer._get_samples(inds)
        parts = model.loss(rollout_data, [p[rollout_data.indices] for p in old_parameters], 0.2)
        grads = th.autograd.grad(parts.value_loss, value_parameters)
        assert all(th.all(grad == 0) for grad in grads) is zero
        assert parts.value_loss.item() == (
            pytest.approx(model.vf_clip_param) if zero else pytest.approx(parts.value_loss_unclipped.item())
        )


def test_kl_coeff_rule_on_a_sequence() -> None:
    kl_coeff, sequence = 0.2, []
    for mean_kl in [0.03, 0.03, 0.001, 0.01, 0.004]:
        kl_coeff = next_kl_coeff(kl_coeff, mean_kl, 0.01)
        sequence.append(kl_coeff)
    assert sequence == pytest.approx([0.3, 0.45, 0.225, 0.225, 0.1125])
    # the bounds themselves change nothing
    assert next_kl_coeff(0.2, 0.02, 0.01) == next_kl_coeff(0.2, 0.005, 0.01) == 0.2


def test_train_updates_kl_coeff_once_per_iteration_with_the_mean_of_every_minibatch(monkeypatch) -> None:
    """Each train() call (2 epochs x 2 minibatches here) updates kl_coeff once, with the mean KL of
    all 4 minibatches (RLlib's old API stack), and logs the coefficient its loss used."""
    loss_kls: list[float] = []
    updates: list[tuple[float, float, float]] = []
    loss, rule = RLlibPPO.loss, ppo_module.next_kl_coeff

    def recorded_loss(self, *args, **kwargs):
        parts = loss(self, *args, **kwargs)
        loss_kls.append(parts.kl.item())
        assert self.kl_coeff == (updates[-1][2] if updates else 0.2)
        return parts

    def recorded_rule(kl_coeff: float, mean_kl: float, kl_target: float) -> float:
        updates.append((kl_coeff, mean_kl, rule(kl_coeff, mean_kl, kl_target)))
        return updates[-1][2]

    monkeypatch.setattr(RLlibPPO, "loss", recorded_loss)
    monkeypatch.setattr(ppo_module, "next_kl_coeff", recorded_rule)
    # a large learning rate moves the policy enough for the coefficient to change
    model = make_model("Pendulum-v1", n_epochs=2, learning_rate=0.02)
    model.learn(48)
    assert len(updates) == 3 and len(loss_kls) == 3 * 4
    for index, (kl_coeff, mean_kl, _) in enumerate(updates):
        assert mean_kl == pytest.approx(np.mean(loss_kls[4 * index : 4 * index + 4]))
        assert kl_coeff == (updates[index - 1][2] if index else 0.2)
    assert len({update[2] for update in updates}) > 1
    assert model.kl_coeff == updates[-1][2]
    assert model.logger.name_to_value["train/kl_coeff"] == updates[-1][0]
    assert model.logger.name_to_value["train/mean_kl"] == pytest.approx(updates[-1][1])


def test_save_load_keeps_the_kl_coefficient(tmp_path) -> None:
    model = make_model("Pendulum-v1", kl_target=0.02, vf_clip_param=5.0)
    model.learn(16)
    model.kl_coeff = 0.0375
    model.save(tmp_path / "model.zip")
    loaded = RLlibPPO.load(tmp_path / "model.zip", env=model.get_env())
    assert (loaded.kl_coeff, loaded.kl_target, loaded.vf_clip_param) == (0.0375, 0.02, 5.0)
    assert isinstance(loaded.rollout_buffer, ppo_module.IndexedRolloutBuffer)
    loaded.learn(16)  # trains on
    # enjoy and the diagnostics load every run with PPO.load: that predicts the same
    obs = model.get_env().reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0],
        PPO.load(tmp_path / "model.zip").predict(obs, deterministic=True)[0],
    )


def test_defaults_and_refused_options() -> None:
    model = RLlibPPO("MlpPolicy", "CartPole-v1", n_steps=8)
    assert (model.vf_coef, model.ent_coef, model.max_grad_norm) == (1.0, 0.0, math.inf)
    assert (model.kl_coeff, model.kl_target, model.vf_clip_param) == (0.2, 0.01, 10.0)
    with pytest.raises(ValueError, match="clamps the squared value error"):
        make_model("CartPole-v1", clip_range_vf=0.2)
    with pytest.raises(ValueError, match=r"IndexedSamplesMixin\), got RolloutBuffer"):
        make_model("CartPole-v1", rollout_buffer_class=RolloutBuffer)


def test_make_train_trains_rllib_ppo(tmp_path) -> None:
    """``make train ALGO=rllib_ppo``'s command line, in-process."""
    main(
        ["--env", "Spread-v0", "--policy", "gnn", "--algo", "rllib_ppo", "--steps", "60", "--n-envs", "1"]
        + ["--threads", "1", "--log-dir", str(tmp_path), "--no-progress-bar"]
    )
    run = tmp_path / "Spread-v0" / "gnn" / "0"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["algo"] == "rllib_ppo" and config["num_timesteps"] >= 60
    progress = list(csv.DictReader((run / "progress.csv").open()))
    for key in ("train/kl_coeff", "train/mean_kl", "train/vf_clipped_fraction"):
        assert progress[-1][key], key
    # the saved model holds the coefficient adapted after its one update
    mean_kl = float(progress[-1]["train/mean_kl"])
    assert RLlibPPO.load(run / "model.zip").kl_coeff == pytest.approx(next_kl_coeff(0.2, mean_kl, 0.01))


def test_unknown_algo_and_algo_specific_yaml_keys(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"unknown algo 'ppo2'; valid algos are \['ppo', 'rllib_ppo'\]"):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=60, algo="ppo2")
    assert "kl_coeff" in algo_keys("rllib_ppo") and "kl_coeff" not in algo_keys("ppo")
    check_algo_keys({"kl_coeff": 0.3, "vf_clip_param": 10.0}, "test", "rllib_ppo")
    entry = yaml.safe_load((ROOT / "zoo_configs" / "gnn.yml").read_text())["Spread-v0"]
    (tmp_path / "gnn.yml").write_text(yaml.safe_dump({"Spread-v0": {**entry, "kl_coeff": 0.3}}))
    with pytest.raises(ValueError, match="unknown hyperparameter 'kl_coeff'"):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=60, config_dir=tmp_path, algo="ppo")


@pytest.mark.expensive
def test_zoo_train_trains_rllib_ppo(tmp_path) -> None:
    cmd = [
        sys.executable,
        "-m",
        "sb3_penguin.experiments.zoo_train",
        "--algo",
        "rllib_ppo",
        "--env",
        "Spread-v0",
    ]
    cmd += ["--gym-packages", "penguin_envs", "--conf-file", str(ROOT / "zoo_configs" / "gnn.yml")]
    cmd += ["-n", "200", "-f", str(tmp_path), "--seed", "0", "--hyperparams", "n_envs:1", "n_steps:16"]
    cmd += ["batch_size:48", "n_epochs:1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    model = RLlibPPO.load(tmp_path / "rllib_ppo" / "Spread-v0_1" / "Spread-v0.zip")
    assert model.num_timesteps >= 200 and "kl_coeff" in out.stdout


def test_a_reproduction_grid_trains_rllib_ppo(tmp_path) -> None:
    from sb3_penguin.experiments.reproduce.presets import PRESETS, filtered
    from sb3_penguin.experiments.reproduce.runner import run_grid

    runs = filtered(PRESETS["smoke"], models=["gnn"], algo="rllib_ppo").runs()
    assert [run.spec()["algo"] for run in runs] == ["rllib_ppo"]
    assert "algo" not in filtered(PRESETS["smoke"], algo="ppo").runs()[0].spec()
    run_grid(runs, tmp_path, workers=1)
    config = yaml.safe_load((runs[0].directory(tmp_path) / "config.yml").read_text())
    assert config["algo"] == "rllib_ppo"
