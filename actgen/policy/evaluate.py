"""Evaluation: a policy's mean score over many episodes, with a 95% confidence interval."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.envs.action_sets import UniformSets
from actgen.envs.suite import get_suite
from actgen.envs.vector import VectorEnv
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.stages import advance

Z_95 = 1.959964


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    score: float
    ci95: float
    """Half-width of the normal-approximation 95% interval of the mean score."""
    episode_return: float


def summarise(scores: np.ndarray, returns: np.ndarray) -> EvalResult:
    count = len(scores)
    spread = float(np.std(scores, ddof=1)) if count > 1 else 0.0
    return EvalResult(count, float(np.mean(scores)), Z_95 * spread / math.sqrt(count), float(np.mean(returns)))


def evaluate(agent: Agent, env: VectorEnv, episodes: int, seed: int) -> EvalResult:
    """Run `episodes` episodes, the same number in every env of `env` (so that short episodes are
    not over-represented), and summarise their scores. Episodes done go to `actgen.stages`, which
    may stop the evaluation."""
    per_env = -(-episodes // env.num_envs)
    scores: list[list[float]] = [[] for _ in range(env.num_envs)]
    returns: list[list[float]] = [[] for _ in range(env.num_envs)]
    obs = env.reset(seed)
    while min(len(s) for s in scores) < per_env:
        choice, params, _ = agent.act(obs, env.action_sets)
        result = env.step(choice, params if env.head.param_dim else None)
        for episode in result.episodes:
            if len(scores[episode.env_index]) < per_env:
                scores[episode.env_index].append(episode.score)
                returns[episode.env_index].append(episode.episode_return)
        if result.episodes:
            advance("evaluation episodes", sum(len(s) for s in scores), per_env * env.num_envs)
        obs = result.obs
    return summarise(_round_robin(scores, episodes), _round_robin(returns, episodes))


def _round_robin(per_env: list[list[float]], episodes: int) -> np.ndarray:
    """The first `episodes` values taken across envs in turn, each env's earliest first."""
    ordered = [values[k] for k in range(len(per_env[0])) for values in per_env]
    return np.asarray(ordered[:episodes])


SPLIT_SEED_OFFSET = {"train": 101, "val": 202, "test": 303}
"""Each split's episodes come from their own fixed seeds, the same for every version evaluated."""
ACTION_STREAM = 1
"""Spawn key of the agent's action draws, apart from the episodes' stream of the same seed."""


class SplitEvaluator:
    """Evaluates policy weights on one split's actions, with sets of the evaluation size."""

    def __init__(self, run: RunConfig, table: EmbeddingTable, device: torch.device | None = None):
        self.run = run
        self.suite = get_suite(run.env)
        self.splits = table.splits
        policy = make_policy(run, self.suite.spec(run), table.dim)
        self.agent = Agent(policy, policy_embeddings(run, table), device or torch.device("cpu"), run.seed, deterministic=run.evaluator.deterministic)

    def make_env(self, split: str, num_envs: int) -> VectorEnv:
        sampler = UniformSets(self.splits.ids(split), self.run.sampling.eval_set_size)
        return self.suite.make_vector_env(self.run, num_envs, sampler)

    def policy_tensors(self) -> dict[str, np.ndarray]:
        return {name: tensor.cpu().numpy() for name, tensor in self.agent.policy.state_dict().items()}

    def __call__(self, tensors: Mapping[str, np.ndarray], split: str, episodes: int) -> EvalResult:
        self.agent.load_weights(tensors)
        seed = self.run.seed * 1000 + SPLIT_SEED_OFFSET[split]
        # The action draws restart too, so that an evaluation depends only on its weights, split and
        # episode count (`actgen eval` reproduces results.json), not on what was evaluated before.
        self.agent.rng = np.random.default_rng([seed, ACTION_STREAM])
        env = self.make_env(split, self.run.evaluator.envs)
        try:
            return evaluate(self.agent, env, episodes, seed)
        finally:
            env.close()
