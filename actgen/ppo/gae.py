"""Generalised advantage estimation over a rollout, with terminations and truncations told apart."""

from __future__ import annotations

import numpy as np


def advantages(
    reward: np.ndarray,
    value: np.ndarray,
    next_value: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """GAE(γ, λ) advantages [T, N].

    `value[t]` is V(s_t); `next_value[t]` is the value of the state step t reached: V(s_{t+1})
    within an episode, the value of the observation where the episode was truncated, or anything
    where it terminated (it is ignored there). The recursion stops at every episode end, because
    s_{t+1} then belongs to the next episode.
    """
    steps = reward.shape[0]
    result = np.zeros_like(reward, dtype=np.float64)
    running = np.zeros(reward.shape[1:], dtype=np.float64)
    for t in reversed(range(steps)):
        bootstrap = np.where(terminated[t], 0.0, next_value[t])
        delta = reward[t] + gamma * bootstrap - value[t]
        continues = ~(terminated[t] | truncated[t])
        running = delta + gamma * lam * continues * running
        result[t] = running
    return result.astype(np.float32)


def next_values(value: np.ndarray, last_value: np.ndarray, truncated: np.ndarray, truncated_value: np.ndarray) -> np.ndarray:
    """The value of the state each step reached, [T, N]: the next step's value, the value after the
    rollout's last step, or (where the episode was truncated) the value of the truncated observation."""
    reached = np.concatenate([value[1:], last_value[None]], axis=0).astype(np.float64)
    reached[truncated] = truncated_value
    return reached
