"""RLlib's PPO loss as a Stable-Baselines3 PPO subclass (the PPO the PEnGUiN paper trained with).

:class:`RLlibPPO` follows RLlib's old API stack (read in Ray 2.61's source), the
``PPOTorchPolicy`` that runs custom ``ModelV2`` networks: its loss in
``rllib/algorithms/ppo/ppo_torch_policy.py``, the KL coefficient of ``KLCoeffMixin`` in
``rllib/policy/torch_mixins.py``, the minibatch loop of ``multi_gpu_train_one_step`` in
``rllib/execution/train_ops.py`` and the update in ``PPO._training_step_old_api_stack`` in
``rllib/algorithms/ppo/ppo.py``. The differences from SB3's PPO:

- the value loss is the squared error to the GAE value target clamped per sample at
  ``vf_clip_param``: ``clamp((V - V_target)^2, 0, vf_clip_param)``, so that a sample whose squared
  error is above it gives no value gradient. SB3's ``clip_range_vf`` (a clip of the change of the
  value) is refused;
- the loss adds ``kl_coeff * mean KL(old || new)``, the exact KL divergence of the action
  distributions computed from their parameters (RLlib's ``prev_action_dist.kl(curr_action_dist)``),
  not SB3's ``approx_kl`` estimate. SB3's buffer keeps only the old log-probabilities, so
  :meth:`RLlibPPO.train` first evaluates the policy that collected the rollout at every sample
  (:meth:`RLlibPPO.old_distribution_parameters`) and each minibatch picks its rows by its sample
  positions (:class:`IndexedRolloutBuffer`, :class:`IndexedDictRolloutBuffer`);
- ``kl_coeff`` adapts after every training iteration (one :meth:`RLlibPPO.train` call, all epochs):
  times 1.5 when the iteration's mean KL is above ``2 * kl_target``, times 0.5 when it is below
  ``0.5 * kl_target`` (:func:`next_kl_coeff`). The mean is that of every minibatch of every epoch,
  as on the old API stack, where ``LearnerInfoBuilder.finalize`` (``rllib/utils/metrics/
  learner_info.py``) averages every ``learn_on_loaded_batch`` result and ``update_kl`` gets its
  ``"kl"``. RLlib's new API stack (``PPOLearner.after_gradient_based_update`` in
  ``rllib/algorithms/ppo/ppo_learner.py``) takes the KL of the last minibatch only (a metric
  logged with ``window=1``). With ``target_kl``, the minibatch that stops training counts too;
- advantages are standardised once over the whole rollout, ``(A - mean) / max(1e-4, std)`` with
  the population std (``standardize_fields`` on the old stack; the new stack's GAE connector
  computes the same), never per minibatch;
- defaults ``vf_coef=1.0`` (``vf_loss_coeff``), ``ent_coef=0.0`` and ``max_grad_norm=inf``
  (``grad_clip=None``: no gradient clipping).

Everything else is SB3's PPO: the clipped surrogate, epochs, minibatches, GAE, the learning rate
schedule, ``target_kl`` early stopping (on SB3's ``approx_kl``) and save/load (``kl_coeff`` is an
attribute, saved with the model). Besides SB3's statistics, each update logs ``train/mean_kl``,
``train/kl_coeff`` (the coefficient its loss used), ``train/vf_clipped_fraction`` (the share of
samples whose squared value error is above ``vf_clip_param``) and ``train/value_loss_clamped``;
``train/value_loss`` stays the unclamped mean squared error, comparable with SB3's PPO.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import (
    DictRolloutBufferSamples,
    GymEnv,
    RolloutBufferSamples,
    Schedule,
    TensorDict,
)
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecNormalize
from torch.distributions import Bernoulli, Categorical, Normal


class IndexedRolloutBufferSamples(NamedTuple):
    """SB3's rollout minibatch and the positions of its samples in the flattened rollout."""

    observations: th.Tensor | TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    indices: th.Tensor


class IndexedSamplesMixin:
    """Makes a rollout buffer's minibatches carry their sample positions (``indices``)."""

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> IndexedRolloutBufferSamples:
        samples: RolloutBufferSamples | DictRolloutBufferSamples
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        indices = th.as_tensor(batch_inds, device=self.device)  # type: ignore[attr-defined]
        # field by field: the type checker cannot count the items of a union of named tuples
        return IndexedRolloutBufferSamples(
            samples.observations,
            samples.actions,
            samples.old_values,
            samples.old_log_prob,
            samples.advantages,
            samples.returns,
            indices,
        )


# The mixin's _get_samples returns a named tuple with one more field (indices) than the buffer's
# own, an override SB3's types cannot express (SB3 ignores its own Dict buffers' override alike).
class IndexedRolloutBuffer(IndexedSamplesMixin, RolloutBuffer):  # type: ignore[misc]
    """SB3's ``RolloutBuffer`` whose minibatches carry their sample positions."""


class IndexedDictRolloutBuffer(IndexedSamplesMixin, DictRolloutBuffer):  # type: ignore[misc]
    """SB3's ``DictRolloutBuffer`` whose minibatches carry their sample positions."""


def _torch_distributions(distribution: Distribution) -> list[th.distributions.Distribution]:
    """The torch distributions of an SB3 distribution (several for ``MultiDiscrete``)."""
    inner = distribution.distribution
    return list(inner) if isinstance(inner, list) else [inner]


def distribution_parameters(distribution: Distribution) -> list[th.Tensor]:
    """The tensors that define ``distribution``, one row per sample.

    ``Normal``: its mean and std; ``Categorical`` and ``Bernoulli``: their logits.

    :raises TypeError: for another torch distribution.
    """
    parameters: list[th.Tensor] = []
    for part in _torch_distributions(distribution):
        if isinstance(part, Normal):
            parameters += [part.loc, part.scale]
        elif isinstance(part, (Categorical, Bernoulli)):
            parameters.append(part.logits)
        else:
            raise TypeError(f"RLlibPPO has no exact KL divergence for {type(part).__name__}")
    return parameters


def kl_divergence(old_parameters: list[th.Tensor], distribution: Distribution) -> th.Tensor:
    """Per sample ``KL(old || new)``, summed over the action dimensions.

    :param old_parameters: :func:`distribution_parameters` of the old distribution.
    :param distribution: the new distribution, of the same kind.
    :return: one KL divergence per sample.
    """
    remaining = iter(old_parameters)
    kls = []
    for part in _torch_distributions(distribution):
        if isinstance(part, Normal):
            old: th.distributions.Distribution = Normal(next(remaining), next(remaining))
        elif isinstance(part, Categorical):
            old = Categorical(logits=next(remaining))
        else:
            old = Bernoulli(logits=next(remaining))
        kl = th.distributions.kl_divergence(old, part)
        kls.append(kl.reshape(len(kl), -1).sum(dim=1))
    return th.stack(kls).sum(dim=0)


def next_kl_coeff(kl_coeff: float, mean_kl: float, kl_target: float) -> float:
    """RLlib's adaptive KL coefficient after a training iteration (``KLCoeffMixin.update_kl``).

    :param mean_kl: the iteration's mean KL divergence.
    :return: ``1.5 * kl_coeff`` above ``2 * kl_target``, ``0.5 * kl_coeff`` below
        ``0.5 * kl_target``, else ``kl_coeff``.
    """
    if mean_kl > 2.0 * kl_target:
        return kl_coeff * 1.5
    if mean_kl < 0.5 * kl_target:
        return kl_coeff * 0.5
    return kl_coeff


class RLlibLoss(NamedTuple):
    """RLlib's PPO loss on a minibatch and its parts (scalar tensors)."""

    #: ``policy_loss + ent_coef * entropy_loss + vf_coef * value_loss + kl_coeff * kl``
    total: th.Tensor
    #: the clipped surrogate, negated
    policy_loss: th.Tensor
    #: mean squared value error, clamped per sample at ``vf_clip_param``
    value_loss: th.Tensor
    #: mean squared value error, unclamped
    value_loss_unclipped: th.Tensor
    #: negated mean entropy (SB3's ``entropy_loss``)
    entropy_loss: th.Tensor
    #: mean exact ``KL(old || new)``
    kl: th.Tensor
    #: SB3's ``approx_kl`` estimate (for ``target_kl``)
    approx_kl: th.Tensor
    #: share of samples whose probability ratio is outside the clip range
    clip_fraction: th.Tensor
    #: share of samples whose squared value error is above ``vf_clip_param``
    vf_clipped_fraction: th.Tensor


class RLlibPPO(PPO):
    """PPO with RLlib's loss: clamped value error, adaptive KL penalty, whole-batch advantages.

    Takes SB3's PPO arguments (see :class:`stable_baselines3.PPO`) with RLlib's defaults for
    ``vf_coef`` (1.0), ``ent_coef`` (0.0) and ``max_grad_norm`` (inf: no clipping), and:

    :param kl_coeff: initial coefficient of the KL penalty (RLlib's ``kl_coeff``); 0 disables it.
    :param kl_target: the KL divergence the coefficient adapts to (RLlib's ``kl_target``).
    :param vf_clip_param: per-sample clamp of the squared value error (RLlib's
        ``vf_clip_param``); ``float("inf")`` disables it.
    :param normalize_advantage: standardise the advantages once over the whole rollout (RLlib
        always does); never per minibatch.
    :param clip_range_vf: not supported (must stay ``None``): ``vf_clip_param`` takes its place.
    :param rollout_buffer_class: ``None`` (an :class:`IndexedRolloutBuffer` or
        :class:`IndexedDictRolloutBuffer` by observation space) or a subclass of
        :class:`IndexedSamplesMixin`: the KL term needs each minibatch's sample positions.
    :raises ValueError: for a ``clip_range_vf`` or a rollout buffer class without sample positions.
    """

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 1.0,
        max_grad_norm: float = math.inf,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        kl_coeff: float = 0.2,
        kl_target: float = 0.01,
        vf_clip_param: float = 10.0,
        _init_setup_model: bool = True,
    ) -> None:
        if clip_range_vf is not None:
            raise ValueError(
                "RLlibPPO does not take clip_range_vf (SB3's clip of the value change); it clamps the "
                "squared value error per sample at vf_clip_param instead"
            )
        if rollout_buffer_class is not None and not issubclass(rollout_buffer_class, IndexedSamplesMixin):
            raise ValueError(
                f"RLlibPPO needs a rollout buffer whose minibatches carry their sample positions (a subclass "
                f"of sb3_penguin.ppo.IndexedSamplesMixin), got {rollout_buffer_class.__name__}"
            )
        self.kl_coeff = float(kl_coeff)
        self.kl_target = float(kl_target)
        self.vf_clip_param = float(vf_clip_param)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=None,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _setup_model(self) -> None:
        if self.rollout_buffer_class is None:
            dict_obs = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = IndexedDictRolloutBuffer if dict_obs else IndexedRolloutBuffer
        super()._setup_model()

    def standardize_advantages(self) -> None:
        """Standardise the rollout buffer's advantages over the whole rollout, in place.

        ``(A - mean) / max(1e-4, std)`` with the population std, as RLlib's ``standardized``.
        """
        advantages = self.rollout_buffer.advantages
        self.rollout_buffer.advantages = (advantages - advantages.mean()) / max(1e-4, advantages.std())

    def _minibatches(self) -> Iterator[IndexedRolloutBufferSamples]:
        """``rollout_buffer.get(batch_size)``: the rollout's minibatches with their sample positions."""
        # the buffer's class is an IndexedSamplesMixin subclass (checked in __init__)
        return cast(Iterator[IndexedRolloutBufferSamples], self.rollout_buffer.get(self.batch_size))

    def old_distribution_parameters(self) -> list[th.Tensor]:
        """The current policy's action distribution at every rollout sample, before any update.

        :return: :func:`distribution_parameters`, one row per sample in the buffer's flat order
            (``IndexedRolloutBufferSamples.indices`` selects a minibatch's rows).
        """
        # the mode the rollout was collected in
        self.policy.set_training_mode(False)
        n_samples = self.rollout_buffer.buffer_size * self.rollout_buffer.n_envs
        columns: list[th.Tensor] = []
        with th.no_grad():
            for rollout_data in self._minibatches():
                parameters = distribution_parameters(self.policy.get_distribution(rollout_data.observations))
                if not columns:
                    columns = [
                        th.empty((n_samples, *p.shape[1:]), dtype=p.dtype, device=p.device)
                        for p in parameters
                    ]
                for column, values in zip(columns, parameters):
                    column[rollout_data.indices] = values
        return columns

    def loss(
        self, rollout_data: IndexedRolloutBufferSamples, old_parameters: list[th.Tensor], clip_range: float
    ) -> RLlibLoss:
        """RLlib's PPO loss on one minibatch, with the current ``kl_coeff``.

        :param rollout_data: the minibatch; its advantages already standardised over the rollout.
        :param old_parameters: the minibatch's rows of :meth:`old_distribution_parameters`.
        :param clip_range: the surrogate's clip range.
        """
        actions = rollout_data.actions
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        # evaluate_actions' computation, keeping the distribution for the KL term
        distribution = self.policy.get_distribution(rollout_data.observations)
        values = self.policy.predict_values(rollout_data.observations).flatten()
        log_prob = distribution.log_prob(actions)
        entropy = distribution.entropy()

        advantages = rollout_data.advantages
        log_ratio = log_prob - rollout_data.old_log_prob
        ratio = th.exp(log_ratio)
        surrogate = th.min(advantages * ratio, advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
        policy_loss = -surrogate.mean()

        squared_error = (values - rollout_data.returns) ** 2
        value_loss = th.clamp(squared_error, 0, self.vf_clip_param).mean()
        # no analytic entropy: SB3's estimate from the log-probabilities
        entropy_loss = -th.mean(-log_prob) if entropy is None else -th.mean(entropy)
        kl = kl_divergence(old_parameters, distribution).mean()
        total = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss + self.kl_coeff * kl
        with th.no_grad():
            approx_kl = th.mean((ratio - 1) - log_ratio)
            clip_fraction = th.mean((th.abs(ratio - 1) > clip_range).float())
            vf_clipped_fraction = th.mean((squared_error > self.vf_clip_param).float())
        return RLlibLoss(
            total,
            policy_loss,
            value_loss,
            squared_error.mean().detach(),
            entropy_loss,
            kl,
            approx_kl,
            clip_fraction,
            vf_clipped_fraction,
        )

    def train(self) -> None:
        """Update the policy on the rollout buffer with RLlib's loss, then adapt ``kl_coeff``."""
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        if self.normalize_advantage:
            self.standardize_advantages()
        old_parameters = self.old_distribution_parameters()
        self.policy.set_training_mode(True)

        parts: list[RLlibLoss] = []
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for rollout_data in self._minibatches():
                loss = self.loss(rollout_data, [p[rollout_data.indices] for p in old_parameters], clip_range)
                parts.append(RLlibLoss(*(value.detach() for value in loss)))
                approx_kl_divs.append(loss.approx_kl.item())
                if self.target_kl is not None and loss.approx_kl.item() > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(
                            f"Early stopping at step {epoch} due to reaching max kl: {loss.approx_kl.item():.2f}"
                        )
                    break

                self.policy.optimizer.zero_grad()
                loss.total.backward()
                # max_grad_norm=inf (RLlib's grad_clip=None) clips nothing
                if math.isfinite(self.max_grad_norm):
                    th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        mean = {name: th.stack(values).mean().item() for name, values in zip(RLlibLoss._fields, zip(*parts))}
        used_kl_coeff = self.kl_coeff
        self.kl_coeff = next_kl_coeff(self.kl_coeff, mean["kl"], self.kl_target)

        explained_var = explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()
        )
        self.logger.record("train/entropy_loss", mean["entropy_loss"])
        self.logger.record("train/policy_gradient_loss", mean["policy_loss"])
        # SB3's value_loss (the mean squared error, unclamped) stays comparable with plain PPO's
        self.logger.record("train/value_loss", mean["value_loss_unclipped"])
        self.logger.record("train/value_loss_clamped", mean["value_loss"])
        self.logger.record("train/vf_clipped_fraction", mean["vf_clipped_fraction"])
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/mean_kl", mean["kl"])
        self.logger.record("train/kl_coeff", used_kl_coeff)
        self.logger.record("train/clip_fraction", mean["clip_fraction"])
        self.logger.record("train/loss", parts[-1].total.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
