"""The PPO update as first written, kept as the reference that the faster one in update.py is
tested (tests/test_update_equivalence.py) and measured (benchmarks/update_speed.py) against:
each minibatch prepares its own observations (one-hot codes normalised as a float64 batch), the
utility head gathers the action keys by advanced indexing and adds and rectifies out of place,
and Adam runs torch's default implementation (a loop of operations over the parameters) instead
of its fused kernel."""

from __future__ import annotations

import torch

from actgen.config import PPOConfig
from actgen.policy.baselines import Policy
from actgen.policy.utility import PolicyOutput, UtilityPolicy
from actgen.ppo.update import UpdatePath


def plain_prepare(policy: UtilityPolicy, obs: torch.Tensor) -> torch.Tensor:
    """StateActorCritic.prepare as first written: integer codes one-hot encoded, then the whole
    float64 batch normalised."""
    if not policy.onehot_codes:
        return policy.prepare(obs)
    features = policy.features(obs)
    return policy.obs_norm(features) if policy.normalize_observations else features.float()


def plain_forward(policy: UtilityPolicy, obs: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor) -> PolicyOutput:
    """UtilityPolicy.forward as first written (its observations' preparation and its utility head)."""
    x = plain_prepare(policy, obs)
    state = policy.actor_body(x)
    hidden = torch.relu(policy.utility_state(state).unsqueeze(1) + keys[action_sets])
    return policy.outputs(x, state, policy.utility_out(hidden).squeeze(-1))


PLAIN = UpdatePath(prepare=lambda policy, obs: obs, forward=plain_forward)
"""Raw observations in, prepared again by every minibatch's forward."""


def plain_optimizer(policy: Policy, config: PPOConfig) -> torch.optim.Adam:
    """Adam as first written, torch's default implementation."""
    return torch.optim.Adam(policy.parameters(), lr=config.lr, eps=config.adam_eps)
