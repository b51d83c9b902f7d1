"""Evaluation: a policy's mean score over many episodes, with a 95% confidence interval."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actgen.envs.vector import VectorEnv
from actgen.policy.agent import Agent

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
    not over-represented), and summarise their scores."""
    per_env = -(-episodes // env.num_envs)
    scores: list[list[float]] = [[] for _ in range(env.num_envs)]
    returns: list[list[float]] = [[] for _ in range(env.num_envs)]
    obs = env.reset(seed)
    while min(len(s) for s in scores) < per_env:
        choice, params, _ = agent.act(obs, env.action_sets)
        result = env.step(choice, params if env.param_dim else None)
        for episode in result.episodes:
            if len(scores[episode.env_index]) < per_env:
                scores[episode.env_index].append(episode.score)
                returns[episode.env_index].append(episode.episode_return)
        obs = result.obs
    return summarise(_round_robin(scores, episodes), _round_robin(returns, episodes))


def _round_robin(per_env: list[list[float]], episodes: int) -> np.ndarray:
    """The first `episodes` values taken across envs in turn, each env's earliest first."""
    ordered = [values[k] for k in range(len(per_env[0])) for values in per_env]
    return np.asarray(ordered[:episodes])
