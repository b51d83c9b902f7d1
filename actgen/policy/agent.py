"""A policy with its action embeddings, acting on numpy observations (what actors and evaluators run)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from actgen.policy.baselines import Policy, sample_actions


class Agent:
    def __init__(self, policy: Policy, embeddings: np.ndarray, device: torch.device, seed: int, deterministic: bool = False):
        self.policy = policy.to(device).eval()
        self.embeddings = torch.as_tensor(embeddings, device=device)
        self.policy.use_action_embeddings(self.embeddings)
        self.device = device
        self.rng = np.random.default_rng(seed)
        self.deterministic = deterministic
        self._keys: torch.Tensor | None = None

    def load_weights(self, tensors: Mapping[str, np.ndarray]) -> None:
        state = {name: torch.from_numpy(np.array(array)) for name, array in tensors.items()}
        self.policy.load_state_dict(state)
        self._keys = None

    @torch.no_grad()
    def act(self, obs: np.ndarray, action_sets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(choice [N], params [N, P], log-probability [N]) for observations [N, ...] and sets [N, K];
        P is the policy's `param_width` (the env's parameters first, `ActionHead.own_params`)."""
        if self._keys is None:
            self._keys = self.policy.action_keys(self.embeddings)
        output = self.policy(torch.as_tensor(obs, device=self.device), torch.as_tensor(action_sets, device=self.device), self._keys, with_value=False)
        return sample_actions(output, self.rng, self.deterministic)
