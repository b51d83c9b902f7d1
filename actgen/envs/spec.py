"""What a policy sees and emits in an environment, in one description (`EnvSuite.spec`).

The learner, the evaluator, the actors, the policy builder and the rollout checks all read an
`EnvSpec`; none of them builds an environment to find out.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class ActionHead:
    """The shape of one decision: a choice among the available set, and its continuous parameters.

    A choice indexes the episode's set of available actions; with `stop_choice`, the index one past
    the set means "stop the episode" (shape stacking). Each of the `param_dim` continuous
    parameters lies in [param_low, param_high] (CREATE's (x, y) placement, stacking's drop x).
    """

    param_dim: int = 0
    param_low: float = -1.0
    param_high: float = 1.0
    stop_choice: bool = False
    params_may_depend_on_choice: bool = False
    """Whether the env applies the parameters to the chosen action, so that a policy may choose
    them after (and given) the choice; False where there are no parameters."""

    def __post_init__(self) -> None:
        if self.param_dim < 0 or self.param_low >= self.param_high:
            raise ValueError(f"bad action head: {self}")
        if self.params_may_depend_on_choice and not self.param_dim:
            raise ValueError("parameters that depend on the choice need parameters")

    def own_params(self, params: np.ndarray) -> np.ndarray | None:
        """The env's parameters [N, param_dim] of an agent's `params` [N, P >= param_dim] (the first
        columns; a policy may add its own after them), or None where the env takes none."""
        return params[:, : self.param_dim] if self.param_dim else None

    def choices(self, set_size: int) -> int:
        """How many choices a set of `set_size` actions offers (the stop choice included)."""
        return set_size + int(self.stop_choice)


@dataclass(frozen=True)
class EnvSpec:
    """One environment as a run configures it."""

    name: str
    metric: str
    """What an episode's `score` measures: "success", "ctr" or "height"."""
    num_actions: int
    """Actions in all splits; their global ids are 0 to num_actions - 1."""
    observation_space: gym.spaces.Box
    """One env's observation: a float32 vector, a vector of small integer codes, or uint8 frames [C, H, W]."""
    head: ActionHead
    set_size: int
    """Available actions in a training episode."""
    eval_set_size: int
    """Available actions in an evaluation episode."""
    observed_actions: int = 0
    """How many of the last entries of a vector observation are the global ids (whole numbers, as
    floats) of actions the env has applied, -1 where none: a policy reads them as those actions'
    embeddings, so that the observation says no more about an action than its embedding does."""
