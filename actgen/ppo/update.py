"""The PPO update (reference §4): clipped surrogate, clipped value loss, entropy bonus."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from actgen.config import PPOConfig
from actgen.policy.baselines import Output, Policy, log_prob_and_entropy


@dataclass
class Batch:
    """Flattened transitions, every field [B, ...], on the learner's device."""

    obs: torch.Tensor
    action_sets: torch.Tensor
    choice: torch.Tensor
    params: torch.Tensor
    logp: torch.Tensor
    """The behaviour policy's log-probabilities, recorded by the actor."""
    advantages: torch.Tensor
    returns: torch.Tensor
    values: torch.Tensor
    """The critic's values before this update (the anchor of the value clipping)."""

    def __len__(self) -> int:
        return len(self.choice)

    def subset(self, index: torch.Tensor) -> Batch:
        return Batch(*(getattr(self, name)[index] for name in self.__dataclass_fields__))


def make_optimizer(policy: Policy, config: PPOConfig) -> torch.optim.Adam:
    """Adam with torch's fused kernel: one pass over all the parameters, not one per tensor and
    operation (on the CPU about a third of the time of the default; the same steps to float
    tolerance, tests/test_update_equivalence.py)."""
    return torch.optim.Adam(policy.parameters(), lr=config.lr, eps=config.adam_eps, fused=True)


def linear_lr(config: PPOConfig, env_steps: int) -> float:
    """The learning rate after `env_steps`: linear from lr to lr * lr_final_fraction over lr_env_steps."""
    progress = min(1.0, env_steps / config.lr_env_steps)
    return config.lr * (1.0 - (1.0 - config.lr_final_fraction) * progress)


@dataclass(frozen=True)
class UpdatePath:
    """How an update turns its batch into policy outputs: `prepare` once per update, then
    `forward` per minibatch on the prepared inputs' rows."""

    prepare: Callable[[Policy, torch.Tensor], torch.Tensor]
    """(policy, observations [B, ...]) -> inputs [B, ...]"""
    forward: Callable[[Policy, torch.Tensor, torch.Tensor, torch.Tensor], Output]
    """(policy, inputs, action sets, action keys) -> outputs"""


PREPARED_ONCE = UpdatePath(
    prepare=lambda policy, obs: policy.prepare(obs),
    forward=lambda policy, inputs, action_sets, keys: policy.forward_prepared(inputs, action_sets, keys),
)
"""The observations one-hot encoded and normalised once per update (bit-identical to doing it
per minibatch: the normaliser changes only after the update, and works element by element)."""


def ppo_losses(policy: Policy, embeddings: torch.Tensor, batch: Batch, config: PPOConfig, param_entropy_coef: float) -> dict[str, torch.Tensor]:
    """The loss terms of one minibatch, and the diagnostics of the ratio."""
    return ppo_terms(policy(batch.obs, batch.action_sets, policy.action_keys(embeddings)), batch, config, param_entropy_coef)


def ppo_terms(output: Output, batch: Batch, config: PPOConfig, param_entropy_coef: float) -> dict[str, torch.Tensor]:
    """The loss terms of the policy's `output` on a minibatch, and the diagnostics of the ratio."""
    log_prob, entropy = log_prob_and_entropy(output, batch.choice, batch.params, param_entropy_coef)
    log_ratio = log_prob - batch.logp
    ratio = log_ratio.exp()
    clipped_ratio = ratio.clamp(1.0 - config.clip, 1.0 + config.clip)
    policy_loss = torch.max(-batch.advantages * ratio, -batch.advantages * clipped_ratio).mean()
    value = output.value
    clipped_value = batch.values + (value - batch.values).clamp(-config.value_clip, config.value_clip)
    value_loss = 0.5 * torch.max((value - batch.returns) ** 2, (clipped_value - batch.returns) ** 2).mean()
    entropy_mean = entropy.mean()
    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_fraction = ((ratio - 1.0).abs() > config.clip).float().mean()
    return {
        "loss": policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy_mean,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy_mean,
        "approx_kl": approx_kl,
        "clip_fraction": clip_fraction,
    }


def ppo_update(policy: Policy, embeddings: torch.Tensor, optimizer: torch.optim.Optimizer, batch: Batch,
               config: PPOConfig, param_entropy_coef: float, generator: torch.Generator, path: UpdatePath = PREPARED_ONCE) -> dict[str, float]:
    """`config.epochs` passes over `batch` in `config.minibatches` shuffled minibatches. A minibatch
    whose loss or gradient is not finite changes nothing; the stats count them (`skipped_minibatches`)
    and average the terms over the others (no terms where none stepped: a metric is never NaN)."""
    if config.normalize_advantages:
        batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
    with torch.no_grad():
        inputs = path.prepare(policy, batch.obs)
    sums: dict[str, float] = {}
    steps = skipped = 0
    for _ in range(config.epochs):
        order = torch.randperm(len(batch), generator=generator).to(batch.choice.device)
        for index in order.chunk(config.minibatches):
            minibatch = batch.subset(index)
            # The keys depend on the weights, which every minibatch's step changes.
            output = path.forward(policy, inputs[index], minibatch.action_sets, policy.action_keys(embeddings))
            terms = ppo_terms(output, minibatch, config, param_entropy_coef)
            optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            gradient_norm = nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm, foreach=True)
            if not (torch.isfinite(terms["loss"]) and torch.isfinite(gradient_norm)):
                # One step of NaN or infinite gradients would make every weight NaN for good (and
                # every actor refuse the weights): the minibatch is left out and counted instead.
                skipped += 1
                continue
            optimizer.step()
            for name, value in terms.items():
                sums[name] = sums.get(name, 0.0) + float(value.detach())
            steps += 1
    stats = {name: total / steps for name, total in sums.items()}
    stats["skipped_minibatches"] = float(skipped)
    stats["explained_variance"] = explained_variance(batch.values, batch.returns)
    return stats


def explained_variance(prediction: torch.Tensor, target: torch.Tensor) -> float:
    variance = float(target.var())
    return 0.0 if variance == 0 else 1.0 - float((target - prediction).var()) / variance
