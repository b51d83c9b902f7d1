"""The PPO update as first written, kept as the reference that the faster one in update.py is
tested (tests/test_update_equivalence.py) and measured (benchmarks/update_speed.py) against:
each minibatch prepares its own observations, and the utility head gathers the action keys
by advanced indexing and adds and rectifies out of place."""

from __future__ import annotations

import torch

from actgen.policy.utility import PolicyOutput, UtilityPolicy
from actgen.ppo.update import UpdatePath


def plain_forward(policy: UtilityPolicy, obs: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor) -> PolicyOutput:
    """UtilityPolicy.forward as first written (its utility head)."""
    x = policy.prepare(obs)
    state = policy.actor_body(x)
    hidden = torch.relu(policy.utility_state(state).unsqueeze(1) + keys[action_sets])
    return policy.outputs(x, state, policy.utility_out(hidden).squeeze(-1))


PLAIN = UpdatePath(prepare=lambda policy, obs: obs, forward=plain_forward)
"""Raw observations in, prepared again by every minibatch's forward."""
