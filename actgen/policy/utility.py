"""The utility policy (paper Eq. 2; reference §3.1-3.3).

    π(a | s, A) = softmax over a' in A of f(s, c_a'),   f(s, c) = w · ReLU(W_s h(s) + W_a P c + b) + b'

h is a state encoder, P a linear projection of the action embedding c, and [W_s, W_a] the first
layer of the utility network applied to the concatenation [h(s); P c]. Split into its state and
action parts, the action part W_a P c is computed once per action (`action_keys`), not once per
(state, action) pair. The critic sees only the state. Parameterised actions add a Beta head over
continuous parameters in [-1, 1], conditioned on the state (the paper's), or on the state and
the chosen action (`policy.params_given_choice`); envs with a stop choice add one logit, computed
from the state, after the set's.

Image observations go through one encoder that the actor and the critic share (the reference's
CNNBase), unless `policy.image_trunk` is "separate". Where the env ends its vector observations
with the ids of the actions it applied (`EnvSpec.observed_actions`), `prepare` replaces each id
by that action's embedding (the one the policy chooses by, `use_action_embeddings`; zeros where a
slot holds none), after normalising the rest: the policy knows an applied action as it knows an
available one, however the env defines it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Beta, Categorical

from actgen.config import PolicyConfig
from actgen.envs.spec import ActionHead
from actgen.policy.normalize import RunningNorm

IMAGE_CHANNELS_CONV = (16, 16, 32, 32, 32)
"""Channels of the five stride-2 3x3 convolutions of the image encoder (reference CNNBase_NEW)."""
UTILITY_INIT_GAIN = 0.01
"""The utility head starts near uniform over the set (reference §3.2)."""
PARAM_EDGE = 1e-6
"""Continuous parameters are kept this far inside the Beta's support, where its density is finite."""


def orthogonal(layer: nn.Module, gain: float, generator: torch.Generator) -> nn.Module:
    nn.init.orthogonal_(layer.weight, gain, generator=generator)
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


def is_image(space: gym.spaces.Box) -> bool:
    return space.dtype == np.uint8 and len(space.shape) == 3


def takes_onehot(space: gym.spaces.Box) -> bool:
    """Whether `space` holds vectors of non-negative integer codes, which a one-hot can encode."""
    return not is_image(space) and np.issubdtype(space.dtype, np.integer) and bool(np.all(space.low >= 0))


class VectorEncoder(nn.Module):
    """Linear-Tanh-Linear-Tanh over a normalised observation vector."""

    def __init__(self, features: int, hidden: int, generator: torch.Generator):
        super().__init__()
        gain = math.sqrt(2)
        self.net = nn.Sequential(
            orthogonal(nn.Linear(features, hidden), gain, generator), nn.Tanh(), orthogonal(nn.Linear(hidden, hidden), gain, generator), nn.Tanh()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class ImageEncoder(nn.Module):
    """Five stride-2 convolutions over uint8 frames [C, H, W] scaled to [0, 1], then a linear layer."""

    def __init__(self, channels: int, height: int, width: int, hidden: int, generator: torch.Generator):
        super().__init__()
        gain = nn.init.calculate_gain("relu")
        layers, previous = [], channels
        for out in IMAGE_CHANNELS_CONV:
            layers += [orthogonal(nn.Conv2d(previous, out, 3, stride=2, padding=1), gain, generator), nn.ReLU()]
            previous = out
        self.conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, channels, height, width)).shape[1]
        self.out = nn.Sequential(orthogonal(nn.Linear(flat, hidden), gain, generator), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.conv(x.float() / 255.0))


@dataclass
class PolicyOutput:
    logits: torch.Tensor
    """[B, K] utilities of the available actions (plus one stop logit where the env has one)."""
    value: torch.Tensor | None
    """[B] the critic's estimate (None where it was not asked for: acting needs none)."""
    params: Beta | None
    """The distribution of the continuous parameters, mapped from [0, 1] to [-1, 1]."""
    params_given_choice: Callable[[torch.Tensor], Beta] | None = None
    """Where the parameters depend on the choice: their distribution given choices [B] (and then
    `params` is None)."""

    def param_distribution(self, choice: torch.Tensor) -> Beta | None:
        """The distribution of the continuous parameters of choices `choice` [B] (None: none)."""
        return self.params_given_choice(choice) if self.params_given_choice is not None else self.params


class StateActorCritic(nn.Module):
    """What every policy of `actgen.policy` shares: the state encoders of the actor and the critic,
    the critic, and (after the subclass's own head, through `_add_param_and_stop_heads`) the
    heads of the continuous parameters and of the stop choice."""

    def __init__(self, observation_space: gym.spaces.Box, config: PolicyConfig, head: ActionHead, normalize_observations: bool,
                 generator: torch.Generator, embedding_dim: int = 0, observed_actions: int = 0):
        super().__init__()
        hidden = config.hidden_dim
        self.image = is_image(observation_space)
        self.observed_actions = observed_actions
        if observed_actions and (self.image or config.observation_encoding == "onehot"):
            raise ValueError("observed action ids end raw vector observations, not images or one-hot codes")
        if head.param_dim and (head.param_low, head.param_high) != (-1.0, 1.0):
            raise ValueError(f"the Beta head draws parameters in [-1, 1], not [{head.param_low}, {head.param_high}]")
        self.head = head
        self.normalize_observations = normalize_observations and not self.image
        if config.observation_encoding == "onehot" and not takes_onehot(observation_space):
            raise ValueError(f"a one-hot observation encoding needs vectors of non-negative integer codes, not {observation_space}")
        self.shared_trunk = self.image and config.image_trunk == "shared"
        if self.image:
            self.actor_body = ImageEncoder(*observation_space.shape, hidden, generator)
            self.critic_body = None if self.shared_trunk else ImageEncoder(*observation_space.shape, hidden, generator)
        else:
            self.onehot_codes = int(observation_space.high.max()) + 1 if config.observation_encoding == "onehot" else 0
            features = (int(np.prod(observation_space.shape)) - observed_actions) * max(1, self.onehot_codes)
            self.obs_norm = RunningNorm((features,))
            inputs = features + observed_actions * embedding_dim
            self.actor_body = VectorEncoder(inputs, hidden, generator)
            self.critic_body = VectorEncoder(inputs, hidden, generator)
        self.critic_head = orthogonal(nn.Linear(hidden, 1), 1.0, generator)
        self.register_buffer("action_embeddings", torch.zeros(0, embedding_dim), persistent=False)

    def use_action_embeddings(self, embeddings: torch.Tensor) -> None:
        """The embeddings [A, d] (row = global id) that describe the actions an observation names:
        the ones the policy chooses by. Not weights: they stay out of the state dict."""
        self.action_embeddings = embeddings.to(self.critic_head.weight.device, torch.float32)

    def _add_param_and_stop_heads(self, hidden: int, generator: torch.Generator) -> None:
        if self.head.param_dim:
            self.param_head = orthogonal(nn.Linear(hidden, 2 * self.head.param_dim), UTILITY_INIT_GAIN, generator)
        if self.head.stop_choice:
            self.stop_head = orthogonal(nn.Linear(hidden, 1), UTILITY_INIT_GAIN, generator)

    @property
    def param_width(self) -> int:
        """Columns of the `params` this policy's agent returns and its PPO update reads."""
        return self.head.param_dim

    def param_distribution(self, state: torch.Tensor) -> Beta | None:
        """The Beta of the continuous parameters in encoded states `state` [B, hidden] (None: none)."""
        if not self.head.param_dim:
            return None
        alpha, beta = (1.0 + nn.functional.softplus(self.param_head(state))).chunk(2, dim=-1)
        return Beta(alpha, beta, validate_args=False)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Vector observations [B, ...] flattened and encoded, before normalisation and without
        the observed action ids: [B, F]."""
        flat = obs.reshape(obs.shape[0], -1)
        flat = flat[:, : flat.shape[1] - self.observed_actions]
        return nn.functional.one_hot(flat.long(), self.onehot_codes).flatten(1) if self.onehot_codes else flat

    def prepare(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the encoders take them (encoded and normalised vectors, the observed
        actions' embeddings after them; raw images)."""
        if self.image:
            return obs
        if self.onehot_codes:
            return self.prepare_onehot(obs)
        features = self.features(obs)
        x = self.obs_norm(features) if self.normalize_observations else features.float()
        return torch.cat([x, self.observed_action_vectors(obs)], dim=1) if self.observed_actions else x

    def prepare_onehot(self, obs: torch.Tensor) -> torch.Tensor:
        """`prepare` of integer codes: each one-hot feature is 0 or 1, so its normalised value is one
        of two, computed once per call for every feature: every feature takes its cold value, and
        each code's feature its hot one (the same bits as normalising the whole one-hot batch,
        without its float64 passes over [B, F])."""
        codes = obs.reshape(obs.shape[0], -1).long()
        hot = codes + self.onehot_codes * torch.arange(codes.shape[1], device=obs.device)
        features = codes.shape[1] * self.onehot_codes
        if self.normalize_observations:
            cold, warm = self.obs_norm(torch.stack([torch.zeros(features, device=obs.device), torch.ones(features, device=obs.device)]))
        else:
            cold, warm = torch.zeros(features, device=obs.device), torch.ones(features, device=obs.device)
        return cold.expand(len(codes), features).clone().scatter_(1, hot, warm[hot])

    def observed_action_vectors(self, obs: torch.Tensor) -> torch.Tensor:
        """The embeddings of the actions named by the last `observed_actions` entries of `obs`,
        zeros where an entry is -1: [B, observed_actions * d]."""
        if not len(self.action_embeddings):
            raise RuntimeError("observations name actions: give the policy their embeddings first (use_action_embeddings)")
        ids = obs.reshape(obs.shape[0], -1)[:, -self.observed_actions :].long()
        present = (ids >= 0).unsqueeze(-1)
        return (self.action_embeddings[ids.clamp(min=0)] * present).flatten(1)

    def critic_value(self, x: torch.Tensor, actor_state: torch.Tensor | None = None) -> torch.Tensor:
        """The critic's estimate [B] of prepared observations `x` (`prepare`); with a shared
        trunk, from the actor's encoding `actor_state` of them where given."""
        if self.shared_trunk:
            features = self.actor_body(x) if actor_state is None else actor_state
        else:
            features = self.critic_body(x)
        return self.critic_head(features).squeeze(-1)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic_value(self.prepare(obs))

    def forward(self, obs: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor, with_value: bool = True):
        """The policy's output for the sets `action_sets` [B, K] (global ids indexing `keys`) in
        states `obs` [B, ...]; without the critic's value unless `with_value`."""
        return self.forward_prepared(self.prepare(obs), action_sets, keys, with_value)

    def forward_prepared(self, x: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor, with_value: bool = True):
        """`forward` of observations already `prepare`d, which depends on no weight: the PPO update
        prepares its whole batch once, not once per minibatch and epoch."""
        raise NotImplementedError

    def optional_value(self, x: torch.Tensor, state: torch.Tensor, with_value: bool) -> torch.Tensor | None:
        """The critic's estimate of prepared observations `x` (actor encoding `state`) if `with_value`, else None."""
        return self.critic_value(x, state) if with_value else None


class UtilityPolicy(StateActorCritic):
    """Every parameter is initialised from its own generator seeded with `seed`, so that policies
    built in different threads of one process start identical."""

    def __init__(self, observation_space: gym.spaces.Box, embedding_dim: int, config: PolicyConfig,
                 head: ActionHead = ActionHead(), normalize_observations: bool = True, seed: int = 0, observed_actions: int = 0):
        g = torch.Generator().manual_seed(seed)
        super().__init__(observation_space, config, head, normalize_observations, g, embedding_dim, observed_actions)
        hidden = config.hidden_dim
        self.action_projection = orthogonal(nn.Linear(embedding_dim, config.action_proj_dim), UTILITY_INIT_GAIN, g)
        self.utility_state = orthogonal(nn.Linear(hidden, hidden), UTILITY_INIT_GAIN, g)
        self.utility_action = orthogonal(nn.Linear(config.action_proj_dim, hidden, bias=False), UTILITY_INIT_GAIN, g)
        self.utility_out = orthogonal(nn.Linear(hidden, 1), UTILITY_INIT_GAIN, g)
        self.params_given_choice = config.params_given_choice
        if self.params_given_choice:
            if not head.params_may_depend_on_choice or head.stop_choice:
                raise ValueError(f"this env's parameters may not depend on the choice ({head})")
            self._add_param_and_stop_heads(2 * hidden, g)
            self.param_tool = nn.Sequential(orthogonal(nn.Linear(embedding_dim, hidden), math.sqrt(2), g), nn.Tanh())
        else:
            self._add_param_and_stop_heads(hidden, g)

    def action_keys(self, embeddings: torch.Tensor) -> torch.Tensor:
        """The action part of the utility's first layer for every action: [A, hidden]; with
        `params_given_choice`, each action's features for the parameters' head after it: [A, 2 * hidden]."""
        keys = self.utility_action(self.action_projection(embeddings))
        return torch.cat([keys, self.param_tool(embeddings)], dim=1) if self.params_given_choice else keys

    def forward_prepared(self, x: torch.Tensor, action_sets: torch.Tensor, keys: torch.Tensor, with_value: bool = True) -> PolicyOutput:
        """Utilities of `action_sets` [B, K] (global ids indexing `keys`) in prepared states `x`."""
        state = self.actor_body(x)
        if not self.params_given_choice:
            return self.outputs(x, state, set_utilities(self.utility_state(state), keys, action_sets, self.utility_out), with_value)
        utility_keys, tool_features = keys.chunk(2, dim=1)
        utilities = set_utilities(self.utility_state(state), utility_keys, action_sets, self.utility_out)

        def params_given(choice: torch.Tensor) -> Beta:
            chosen = action_sets.gather(1, choice.view(-1, 1)).squeeze(1)
            return self.param_distribution(torch.cat([state, tool_features[chosen]], dim=1))

        return PolicyOutput(utilities, self.optional_value(x, state, with_value), None, params_given)

    def outputs(self, x: torch.Tensor, state: torch.Tensor, utilities: torch.Tensor, with_value: bool = True) -> PolicyOutput:
        """The outputs for prepared observations `x` [B, ...], their encoding `state` [B, hidden]
        and the set's utilities [B, K]: the stop logit appended, the critic's value (if
        `with_value`), the parameters' distribution."""
        logits = torch.cat([utilities, self.stop_head(state)], dim=1) if self.head.stop_choice else utilities
        return PolicyOutput(logits, self.optional_value(x, state, with_value), self.param_distribution(state))


class SetUtilities(torch.autograd.Function):
    """w · ReLU(state_part[b] + keys[action_sets[b, k]]) + bias for states `state_part` [B, H], a
    table of action keys [A, H] and sets `action_sets` [B, K]: the utilities [B, K].

    The [B, K, H] hidden tensor between the two is the largest of the update (6.5 MB for 512
    states, sets of 50 and 64 units), and each elementwise pass over it went to memory. Here it is
    made a block of rows at a time, small enough to stay in a core's cache, in the forward and
    again in the backward, which keeps none of it: the same values and gradients as the whole
    tensor's (bit for bit on one thread here: tests/test_update_equivalence.py) for far fewer
    bytes moved (docs/gridworld.md, "Time to score", has the times). The keys' gradient is summed
    with index_add_, in the ids' order."""

    @staticmethod
    def forward(ctx, state_part: torch.Tensor, keys: torch.Tensor, action_sets: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        utilities = state_part.new_empty(action_sets.shape)
        for rows, hidden in _hidden_blocks(state_part, keys, action_sets):
            torch.addmm(bias, hidden.view(-1, hidden.shape[-1]), weight.t(), out=utilities[rows].view(-1, 1))
        ctx.save_for_backward(state_part, keys, action_sets, weight)
        return utilities

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, None, torch.Tensor, torch.Tensor]:
        state_part, keys, action_sets, weight = ctx.saved_tensors
        width = keys.shape[1]
        grad_state, grad_keys, grad_weight = torch.empty_like(state_part), torch.zeros_like(keys), torch.zeros(width, dtype=weight.dtype, device=weight.device)
        for rows, hidden in _hidden_blocks(state_part, keys, action_sets):
            grad_rows = grad[rows]
            grad_weight.addmv_(hidden.view(-1, width).t(), grad_rows.reshape(-1))
            grad_hidden = torch.mul(grad_rows.unsqueeze(-1), weight.view(-1)).mul_(hidden.sign_())  # ReLU's backward: 0 where it gave 0
            torch.sum(grad_hidden, dim=1, out=grad_state[rows])
            grad_keys.index_add_(0, action_sets[rows].reshape(-1), grad_hidden.view(-1, width))
        return grad_state, grad_keys, None, grad_weight.view_as(weight), grad.sum().reshape(1)


HIDDEN_BLOCK_ELEMENTS = 1 << 18
"""Elements of one block of `SetUtilities`' hidden tensor on a CPU (1 MiB, a core's L2 cache here)."""
BLOCK_PAIRS_MULTIPLE = 64
"""A block's (state, action) pairs are a multiple of this, so that the output layer's matrix
product tiles each block as it tiles the whole batch, and rounds each utility alike."""


def rows_per_block(count: int, set_size: int, width: int, device: torch.device) -> int:
    """Rows of `SetUtilities`' blocks: as many as HIDDEN_BLOCK_ELEMENTS hold on a CPU, rounded
    down to a whole multiple of BLOCK_PAIRS_MULTIPLE pairs; all of them on an accelerator, whose
    memory is not a CPU cache."""
    if device.type != "cpu":
        return max(count, 1)
    step = BLOCK_PAIRS_MULTIPLE // math.gcd(set_size, BLOCK_PAIRS_MULTIPLE)
    return max(step, HIDDEN_BLOCK_ELEMENTS // max(set_size * width, 1) // step * step)


def _hidden_blocks(state_part: torch.Tensor, keys: torch.Tensor, action_sets: torch.Tensor) -> Iterator[tuple[slice, torch.Tensor]]:
    """ReLU(state_part[rows] + keys[action_sets[rows]]) [rows, K, H], a block of rows at a time."""
    count, set_size = action_sets.shape
    width = keys.shape[1]
    per_block = rows_per_block(count, set_size, width, state_part.device)
    for start in range(0, count, per_block):
        rows = slice(start, start + per_block)
        hidden = keys.index_select(0, action_sets[rows].reshape(-1)).view(-1, set_size, width)
        yield rows, hidden.add_(state_part[rows].unsqueeze(1)).relu_()


def set_utilities(state_part: torch.Tensor, keys: torch.Tensor, action_sets: torch.Tensor, out: nn.Linear) -> torch.Tensor:
    """The utilities [B, K] of sets `action_sets` [B, K] (ids of `keys` rows) by the output layer
    `out` (hidden -> 1) over ReLU(state_part + keys): `SetUtilities`."""
    return SetUtilities.apply(state_part, keys, action_sets, out.weight, out.bias)


def log_prob_and_entropy(output: PolicyOutput, choice: torch.Tensor, params: torch.Tensor, continuous_entropy_coef: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The log-probability of (choice, params) and the entropy (discrete + coef * continuous).

    Where the parameters depend on the choice, their entropy is that of their distribution given
    the choice taken: over a batch drawn from the policy, an estimate of E_c H(params | c), so
    that the sum estimates the joint entropy H(choice, params) (with the coefficient on its
    continuous part)."""
    categorical = Categorical(logits=output.logits, validate_args=False)
    log_prob = categorical.log_prob(choice)
    entropy = categorical.entropy()
    distribution = output.param_distribution(choice)
    if distribution is not None:
        log_prob = log_prob + params_log_prob(distribution, params)
        entropy = entropy + continuous_entropy_coef * distribution.entropy().sum(-1)
    return log_prob, entropy


def params_log_prob(distribution: Beta, params: torch.Tensor) -> torch.Tensor:
    """log-density of parameters in [-1, 1] under a Beta on [0, 1] mapped by u -> 2u - 1."""
    unit = ((params + 1.0) / 2.0).clamp(PARAM_EDGE, 1.0 - PARAM_EDGE)
    return distribution.log_prob(unit).sum(-1) - params.shape[-1] * math.log(2.0)


@torch.no_grad()
def sample_actions(output: PolicyOutput, rng: np.random.Generator, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(choice [B], params [B, P] in [-1, 1], log-probability [B]) drawn with `rng`: the choice
    first, then the parameters (given it, where they depend on it).

    Sampling uses the caller's numpy generator, not torch's global one, so that actors running
    as threads of one process draw exactly what they would draw as processes.
    """
    probabilities = torch.softmax(output.logits.double(), dim=-1).cpu().numpy()
    if deterministic:
        choice = probabilities.argmax(axis=1)
    else:
        cumulative = probabilities.cumsum(axis=1)
        draws = rng.random((len(probabilities), 1)) * cumulative[:, -1:]
        choice = np.minimum((cumulative < draws).sum(axis=1), probabilities.shape[1] - 1)
    choice_t = torch.as_tensor(choice, device=output.logits.device)
    log_prob = choice_log_prob(output.logits, choice_t)
    distribution = output.param_distribution(choice_t)
    if distribution is None:
        return choice.astype(np.int64), np.zeros((len(choice), 0), dtype=np.float32), log_prob.cpu().numpy().astype(np.float32)
    params = sample_params(distribution, rng, deterministic)
    log_prob = log_prob + params_log_prob(distribution, torch.as_tensor(params, device=output.logits.device))
    return choice.astype(np.int64), params, log_prob.cpu().numpy().astype(np.float32)


def choice_log_prob(logits: torch.Tensor, choice: torch.Tensor) -> torch.Tensor:
    """Categorical(logits=logits).log_prob(choice), to the same bits (the logits normalised by
    their logsumexp, then the choice's picked), without building the distribution's object."""
    normalised = logits - logits.logsumexp(dim=-1, keepdim=True)
    return normalised.gather(-1, choice.long().unsqueeze(-1)).squeeze(-1)


def sample_params(distribution: Beta, rng: np.random.Generator, deterministic: bool = False) -> np.ndarray:
    """Continuous parameters [B, P] in [-1, 1] drawn with `rng` (the Beta's mean if `deterministic`)."""
    alpha = distribution.concentration1.double().cpu().numpy()
    beta = distribution.concentration0.double().cpu().numpy()
    unit = alpha / (alpha + beta) if deterministic else rng.beta(alpha, beta)
    return (np.clip(unit, PARAM_EDGE, 1.0 - PARAM_EDGE) * 2.0 - 1.0).astype(np.float32)
