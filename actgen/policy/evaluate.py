"""Evaluation: a policy's mean score over many episodes, with a 95% confidence interval.

A success rate (the metric "success": every score 0 or 1) gets a Wilson score interval, which stays
inside [0, 1] and has a width even when every episode succeeded or every one failed; any other
metric (click-through rate, tower height) gets the normal-approximation interval of its mean.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.envs.action_sets import UniformSets
from actgen.envs.suite import get_suite
from actgen.envs.vector import VectorEnv
from actgen.message import FlatMessage
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.stages import advance

Z_95 = 1.959964
IntervalKind = Literal["wilson", "normal"]
BINARY_METRICS = frozenset({"success"})
"""Metrics whose every score is 0 or 1: their mean is a rate, with a Wilson interval."""


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    score: float
    ci95: float
    """Half-width of the 95% interval: (high - low) / 2."""
    episode_return: float
    low: float
    high: float
    """Bounds of the 95% interval of the mean score."""
    interval: IntervalKind


def interval_kind(metric: str) -> IntervalKind:
    """The interval a metric's mean gets: Wilson for a rate, normal otherwise."""
    return "wilson" if metric in BINARY_METRICS else "normal"


def wilson_interval(rate: float, count: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a success rate observed over `count` trials."""
    centre = (rate + z * z / (2 * count)) / (1 + z * z / count)
    spread = z / (1 + z * z / count) * math.sqrt(rate * (1 - rate) / count + z * z / (4 * count * count))
    return max(0.0, centre - spread), min(1.0, centre + spread)


def normal_interval(scores: np.ndarray, z: float = Z_95) -> tuple[float, float]:
    """The normal-approximation interval of the mean of `scores` (sample standard deviation)."""
    mean = float(np.mean(scores))
    spread = float(np.std(scores, ddof=1)) if len(scores) > 1 else 0.0
    half = z * spread / math.sqrt(len(scores))
    return mean - half, mean + half


@dataclass(frozen=True)
class EvalReport(FlatMessage):
    """One evaluation of one split, as the evaluator announces it on the bus (`actgen.eval`)."""

    split: str
    phase: str
    """"validation" (choosing the best version) or "final" (results.json)."""
    version: int
    metric: str
    episodes: int
    score: float
    ci95: float
    episode_return: float

    @classmethod
    def of(cls, split: str, phase: str, version: int, metric: str, result: EvalResult) -> EvalReport:
        return cls(split, phase, version, metric, result.episodes, result.score, result.ci95, result.episode_return)


def summarise(scores: np.ndarray, returns: np.ndarray, interval: IntervalKind = "normal") -> EvalResult:
    """The mean score and return of some episodes, with the mean score's 95% interval."""
    mean = float(np.mean(scores))
    low, high = wilson_interval(mean, len(scores)) if interval == "wilson" else normal_interval(scores)
    return EvalResult(len(scores), mean, (high - low) / 2, float(np.mean(returns)), low, high, interval)


def evaluate(agent: Agent, env: VectorEnv, episodes: int, seed: int, interval: IntervalKind = "normal") -> EvalResult:
    """Run `episodes` episodes, the same number in every env of `env` (so that short episodes are
    not over-represented), and summarise their scores. Episodes done go to `actgen.stages`, which
    may stop the evaluation."""
    per_env = -(-episodes // env.num_envs)
    scores: list[list[float]] = [[] for _ in range(env.num_envs)]
    returns: list[list[float]] = [[] for _ in range(env.num_envs)]
    obs = env.reset(seed)
    while min(len(s) for s in scores) < per_env:
        choice, params, _ = agent.act(obs, env.action_sets)
        result = env.step(choice, env.head.own_params(params))
        for episode in result.episodes:
            if len(scores[episode.env_index]) < per_env:
                scores[episode.env_index].append(episode.score)
                returns[episode.env_index].append(episode.episode_return)
        if result.episodes:
            advance("evaluation episodes", sum(len(s) for s in scores), per_env * env.num_envs)
        obs = result.obs
    return summarise(_round_robin(scores, episodes), _round_robin(returns, episodes), interval)


def _round_robin(per_env: list[list[float]], episodes: int) -> np.ndarray:
    """The first `episodes` values taken across envs in turn, each env's earliest first."""
    ordered = [values[k] for k in range(len(per_env[0])) for values in per_env]
    return np.asarray(ordered[:episodes])


SPLIT_SEED_OFFSET = {"train": 101, "val": 404, "test": 303}
"""Each split's final episodes come from their own fixed seeds, the same for every version evaluated."""
SELECTION_SEED_OFFSET = 202
"""The validation episodes that choose the best version during training: apart from the final
validation episodes, so that the final validation score is not measured on the episodes it was
chosen by."""
ACTION_STREAM = 1
"""Spawn key of the agent's action draws, apart from the episodes' stream of the same seed."""


class SplitEvaluator:
    """Evaluates policy weights on one split's actions, with sets of the evaluation size."""

    def __init__(self, run: RunConfig, table: EmbeddingTable, device: torch.device | None = None):
        self.run = run
        self.suite = get_suite(run.env)
        self.splits = table.splits
        self.interval = interval_kind(self.suite.metric)
        policy = make_policy(run, self.suite.spec(run), table.dim)
        self.agent = Agent(policy, policy_embeddings(run, table), device or torch.device("cpu"), run.seed, deterministic=run.evaluator.deterministic)

    def make_env(self, split: str, num_envs: int) -> VectorEnv:
        sampler = UniformSets(self.splits.ids(split), self.run.sampling.eval_set_size)
        return self.suite.make_vector_env(self.run, num_envs, sampler)

    def policy_tensors(self) -> dict[str, np.ndarray]:
        return {name: tensor.cpu().numpy() for name, tensor in self.agent.policy.state_dict().items()}

    def __call__(self, tensors: Mapping[str, np.ndarray], split: str, episodes: int) -> EvalResult:
        """The final evaluation of `tensors` on `split` (results.json, `actgen eval`)."""
        return self._run(tensors, split, episodes, self.episode_seed(SPLIT_SEED_OFFSET[split]))

    def select(self, tensors: Mapping[str, np.ndarray], episodes: int) -> EvalResult:
        """The validation that chooses the best version during training."""
        return self._run(tensors, "val", episodes, self.episode_seed(SELECTION_SEED_OFFSET))

    def episode_seed(self, offset: int) -> int:
        return self.run.seed * 1000 + offset

    def _run(self, tensors: Mapping[str, np.ndarray], split: str, episodes: int, seed: int) -> EvalResult:
        self.agent.load_weights(tensors)
        # The action draws restart too, so that an evaluation depends only on its weights, split and
        # episode count (`actgen eval` reproduces results.json), not on what was evaluated before.
        self.agent.rng = np.random.default_rng([seed, ACTION_STREAM])
        env = self.make_env(split, self.run.evaluator.envs)
        try:
            return evaluate(self.agent, env, episodes, seed, self.interval)
        finally:
            env.close()
