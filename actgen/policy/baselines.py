"""The policy baselines (paper §5.1; reference §3.4): policies that act through a point in the
action embedding space instead of scoring each available action with f(s, c).

Both take the same inputs as the utility policy (`forward(obs, action_sets, keys)`, with the
embeddings themselves as the keys) and share its state encoders, critic and heads for the
continuous parameters and the stop choice (`StateActorCritic`).

`NearestNeighbourPolicy` (`policy.kind=nearest`; Dulac-Arnold et al. 2015, the reference's
`--distance-based`): the actor outputs a diagonal Gaussian over the embedding space, conditioned
on the state, and the action taken is the one of the episode's *available* set (the training set
in training, the validation or test set in evaluation) whose embedding is L2-nearest to the point
drawn. PPO trains on the log-density of that point (plus the env's parameters' and the stop
choice's log-probabilities). Its entropy enters the bonus as the mean over the embedding's
dimensions (`policy.point_entropy=mean`, the reference's CREATE setting), so that its scale does
not grow with the embedding's size, or summed (`sum`, the reference's grid setting). With a
stop choice, a Bernoulli of logit s(state) - log K decides between stopping and the nearest action,
so that stopping starts as likely as in the utility policy (one choice of K + 1).

`DistancePolicy` (`policy.kind=distance`): the actor outputs a point p(state), and the utility of
an available action is -||p - c_a||²: a softmax over the set as in the utility policy, which PPO,
sampling and evaluation treat exactly as the utility policy's (`PolicyOutput`).

How the point travels in a rollout: in `params`, after the env's own parameters (so `params` is
[T, N, param_dim + d], `StateActorCritic.param_width`; the env steps with the first `param_dim`
columns only, `ActionHead.own_params`). The point is kept inside the box [-R, R]^d with R =
`POINT_BOX` times the largest embedding coordinate of any action, and stored divided by R, so that
`params` keeps the bus's range [-1, 1]; the log-density is that of the stored (clipped) point. A
point that far beyond every embedding picks the same actions as a nearer one along its direction.
The Gaussian is bounded to match: its mean is R tanh(m / R) (the identity near the embeddings)
and each standard deviation lies between `STD_FLOOR` and R (`POINT_INITIAL_STD` at the head's
initialisation). Unbounded, the entropy bonus widened the spread until nearly every draw was
clipped to the box and the action taken said nothing about the state (docs/gridworld.md,
"Baselines").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Bernoulli, Beta, Normal

from actgen.config import PolicyConfig
from actgen.envs.spec import ActionHead
from actgen.policy import utility
from actgen.policy.utility import UTILITY_INIT_GAIN, PolicyOutput, StateActorCritic, UtilityPolicy, orthogonal, params_log_prob, sample_params

POINT_BOX = 2.0
"""Half-width of the box the nearest-neighbour point is kept in, in units of the largest embedding coordinate."""
STD_FLOOR = 1e-3
"""The smallest standard deviation of the nearest-neighbour Gaussian."""
POINT_INITIAL_STD = math.log(2.0) + STD_FLOOR
"""Its standard deviations where the head outputs 0 (softplus(0) + floor, as an unbounded head's)."""


def squared_distances(point: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """||point_b - candidates_bk||² for points [B, d] and candidates [B, K, d]: [B, K]."""
    return (candidates - point.unsqueeze(1)).square().sum(-1)


def bounded_point(mean: torch.Tensor, spread: torch.Tensor, box: torch.Tensor) -> Normal:
    """The Gaussian of the head's outputs `mean` and `spread` [B, d]: its mean R tanh(mean / R) and
    standard deviations STD_FLOOR + (R - STD_FLOOR) sigmoid(spread + shift), with R = `box` and the
    shift that makes a spread of 0 give `POINT_INITIAL_STD` (or R / 2 in a box narrower than twice it)."""
    width = box - STD_FLOOR
    initial = torch.clamp(box / 2, max=POINT_INITIAL_STD) - STD_FLOOR
    shift = torch.log(initial / (width - initial))
    std = STD_FLOOR + width * torch.sigmoid(spread + shift)
    return Normal(box * torch.tanh(mean / box), std, validate_args=False)


def nearest_choice(point: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """The index in each set of the candidate nearest to its point (the first of equals): [B]."""
    return squared_distances(point, candidates).argmin(dim=-1)


class PointPolicy(StateActorCritic):
    """A policy whose actor outputs `POINT_OUTPUTS` numbers per embedding dimension; every
    parameter is drawn from its own generator seeded with `seed`, as in `UtilityPolicy`."""

    POINT_OUTPUTS = 1

    def __init__(self, observation_space: gym.spaces.Box, embedding_dim: int, config: PolicyConfig,
                 head: ActionHead = ActionHead(), normalize_observations: bool = True, seed: int = 0, observed_actions: int = 0):
        g = torch.Generator().manual_seed(seed)
        super().__init__(observation_space, config, head, normalize_observations, g, embedding_dim, observed_actions)
        self.embedding_dim = embedding_dim
        self.entropy_over_dims = config.point_entropy
        self.point_head = orthogonal(nn.Linear(config.hidden_dim, self.POINT_OUTPUTS * embedding_dim), UTILITY_INIT_GAIN, g)
        self._add_param_and_stop_heads(config.hidden_dim, g)

    def action_keys(self, embeddings: torch.Tensor) -> torch.Tensor:
        """The embeddings themselves: the point lives in their space."""
        return embeddings


class DistancePolicy(PointPolicy):
    """Utilities -||p(s) - c_a||² of the available actions (see the module's docstring)."""

    def forward_prepared(self, x: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor, with_value: bool = True) -> PolicyOutput:
        """Utilities of `action_sets` [B, K] (global ids indexing `keys`) in prepared states `x`."""
        state = self.actor_body(x)
        logits = -squared_distances(self.point_head(state), keys[action_sets])
        if self.head.stop_choice:
            logits = torch.cat([logits, self.stop_head(state)], dim=1)
        return PolicyOutput(logits, self.optional_value(x, state, with_value), self.param_distribution(state))


@dataclass
class PointOutput:
    point: Normal
    """[B, d] the distribution of the point in embedding space."""
    box: torch.Tensor
    """The half-width R of the box the point is kept in (a scalar)."""
    keys: torch.Tensor
    """[N, d] the embeddings of every action."""
    action_sets: torch.Tensor
    """[B, K] the available actions (global ids indexing `keys`)."""
    value: torch.Tensor | None
    """[B] the critic's estimate (None where it was not asked for)."""
    params: Beta | None
    """The distribution of the env's continuous parameters, mapped from [0, 1] to [-1, 1]."""
    stop_logit: torch.Tensor | None
    """[B] the logit of stopping rather than taking the nearest action (None: no stop choice)."""
    entropy_over_dims: Literal["mean", "sum"] = "mean"
    """How the point's entropy per dimension makes its entropy: `mean` or `sum` (`policy.point_entropy`)."""

    def point_entropy(self) -> torch.Tensor:
        """[B] the point's entropy, averaged or summed over the embedding's dimensions."""
        per_dimension = self.point.entropy()
        return per_dimension.mean(-1) if self.entropy_over_dims == "mean" else per_dimension.sum(-1)

    def candidates(self) -> torch.Tensor:
        """[B, K, d] the embeddings of the available actions: gathered only to choose among them,
        since the log-probability needs the point alone (a [B, K, d] copy per update pass would
        cost as much as the utility head's, for nothing)."""
        return self.keys[self.action_sets]


class NearestNeighbourPolicy(PointPolicy):
    """A Gaussian point in embedding space; the nearest available action (see the module's docstring)."""

    POINT_OUTPUTS = 2

    @property
    def param_width(self) -> int:
        return self.head.param_dim + self.embedding_dim

    def forward_prepared(self, x: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor, with_value: bool = True) -> PointOutput:
        """The point's distribution in prepared states `x`, with the sets `action_sets` [B, K] (global ids indexing `keys`)."""
        state = self.actor_body(x)
        mean, spread = self.point_head(state).chunk(2, dim=-1)
        box = POINT_BOX * keys.abs().max()
        point = bounded_point(mean, spread, box)
        stop_logit = self.stop_head(state).squeeze(-1) - math.log(action_sets.shape[1]) if self.head.stop_choice else None
        return PointOutput(point, box, keys, action_sets, self.optional_value(x, state, with_value), self.param_distribution(state),
                           stop_logit, self.entropy_over_dims)


Policy = UtilityPolicy | NearestNeighbourPolicy | DistancePolicy
Output = PolicyOutput | PointOutput


def point_log_prob_and_entropy(output: PointOutput, choice: torch.Tensor, params: torch.Tensor, continuous_entropy_coef: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The log-probability of (choice, params [B, param_dim + d]) and the entropy (point + stop + coef * parameters)."""
    env_dim = params.shape[-1] - output.keys.shape[-1]
    log_prob = output.point.log_prob(params[..., env_dim:] * output.box).sum(-1)
    entropy = output.point_entropy()
    if output.params is not None:
        log_prob = log_prob + params_log_prob(output.params, params[..., :env_dim])
        entropy = entropy + continuous_entropy_coef * output.params.entropy().sum(-1)
    if output.stop_logit is not None:
        stop = Bernoulli(logits=output.stop_logit, validate_args=False)
        log_prob = log_prob + stop.log_prob((choice == output.action_sets.shape[1]).to(output.stop_logit.dtype))
        entropy = entropy + stop.entropy()
    return log_prob, entropy


@torch.no_grad()
def sample_point_actions(output: PointOutput, rng: np.random.Generator, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(choice [B], params [B, param_dim + d], log-probability [B]) drawn with `rng`: the point
    (its mean if `deterministic`), the nearest available action, then stop and the env's parameters."""
    mean = output.point.loc.double().cpu().numpy()
    drawn = mean if deterministic else mean + output.point.scale.double().cpu().numpy() * rng.standard_normal(mean.shape)
    stored = np.clip(drawn / float(output.box), -1.0, 1.0).astype(np.float32)
    device = output.keys.device
    choice = nearest_choice(torch.as_tensor(stored, device=device) * output.box, output.candidates()).cpu().numpy()
    if output.stop_logit is not None:
        stop_probability = torch.sigmoid(output.stop_logit.double()).cpu().numpy()
        stopped = stop_probability > 0.5 if deterministic else rng.random(len(choice)) < stop_probability
        choice = np.where(stopped, output.action_sets.shape[1], choice)
    env_params = sample_params(output.params, rng, deterministic) if output.params is not None else np.zeros((len(choice), 0), np.float32)
    params = np.concatenate([env_params, stored], axis=1)
    log_prob, _ = point_log_prob_and_entropy(output, torch.as_tensor(choice, device=device), torch.as_tensor(params, device=device), 0.0)
    return choice.astype(np.int64), params, log_prob.cpu().numpy().astype(np.float32)


def log_prob_and_entropy(output: Output, choice: torch.Tensor, params: torch.Tensor, continuous_entropy_coef: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The log-probability of (choice, params) and the entropy, for the output of any `Policy`."""
    if isinstance(output, PointOutput):
        return point_log_prob_and_entropy(output, choice, params, continuous_entropy_coef)
    return utility.log_prob_and_entropy(output, choice, params, continuous_entropy_coef)


def sample_actions(output: Output, rng: np.random.Generator, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(choice [B], params [B, P], log-probability [B]) drawn with `rng`, for the output of any `Policy`."""
    if isinstance(output, PointOutput):
        return sample_point_actions(output, rng, deterministic)
    return utility.sample_actions(output, rng, deterministic)
