"""Scripted players scored like a trained policy: each split's mean score with its 95% interval, in results.json.

`actgen baseline --env stacking --policy heuristic --run runs/stacking-heuristic` plays seeded
episodes with sets drawn from each split's actions, as the evaluator does for a trained policy
(`sampling.eval_set_size` actions a set, the same seeds per split), and writes the run directory's
results.json in the evaluator's format, with the method `scripted-<policy>` and no training
(`env_steps` 0). The interval is the metric's (`actgen.policy.evaluate.interval_kind`): Wilson for a
success rate, the normal interval of the mean otherwise (tower heights).

An env offers players through `PLAYERS`: the import path of a `Baselines`, which makes a gym env
whose episodes draw their sets from given actions and names the players, each built from that env
and a seed and called with an observation for the next action. A player that needs an env of its
own (CREATE's scripts place tools of every split) names it in `own_envs`. A player may read the env's own
state (the stacking heuristic knows every shape's geometry): these are yardsticks, not learners.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from actgen.config import RunConfig
from actgen.envs.suite import get_suite
from actgen.errors import UserError
from actgen.policy.evaluate import SPLIT_SEED_OFFSET, EvalResult, interval_kind, summarise
from actgen.runs import RunDir
from actgen.splits import SPLIT_NAMES

Player = Callable[[Any], Any]
"""The next action for an observation."""
PLAYERS = {"stacking": "actgen.envs.stacking.policies:BASELINES", "create": "actgen.envs.create.scripted:BASELINES"}
"""Each env's `Baselines`, as "module:attribute"."""


@dataclass(frozen=True)
class Baselines:
    make_env: Callable[[RunConfig, np.ndarray], gym.Env]
    """A gym env of the run's settings whose every episode offers a set drawn from these action ids."""
    players: Mapping[str, Callable[[gym.Env, int], Player]]
    """Each player by name, built from the env and a seed."""
    own_envs: Mapping[str, Callable[[RunConfig, np.ndarray], gym.Env]] = field(default_factory=dict)
    """The env of a player that does not play in `make_env`'s, by the player's name."""


class RandomPlayer:
    """Uniform over the env's whole action space (the set's actions, a stop, parameters)."""

    def __init__(self, env: gym.Env, seed: int):
        self.space = env.action_space
        self.space.seed(seed)

    def __call__(self, obs: Any) -> Any:
        return self.space.sample()


def baselines(env: str) -> Baselines:
    """The scripted players of `env`; a user error for an env that has none."""
    if env not in PLAYERS:
        raise UserError(f"the {env} env has no scripted players (envs with some: {', '.join(PLAYERS)})")
    module, attribute = PLAYERS[env].split(":")
    return getattr(importlib.import_module(module), attribute)


def play_episode(env: gym.Env, player: Player, seed: int | None) -> tuple[float, float]:
    """One episode (from `reset(seed=seed)`): its score (`info["score"]` at the end) and its return."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(player(obs))
        total += float(reward)
        if terminated or truncated:
            return float(info["score"]), total


def evaluate_player(run: RunConfig, policy: str, split: str, episodes: int) -> EvalResult:
    """`episodes` seeded episodes of the player `policy` on the actions of `split`."""
    offered = baselines(run.env)
    if policy not in offered.players:
        raise UserError(f"the {run.env} env has no scripted player {policy!r}; choose one of: {', '.join(offered.players)}")
    actions = get_suite(run.env).splits(run).ids(split)
    env = offered.own_envs.get(policy, offered.make_env)(run, actions)
    seed = run.seed * 1000 + SPLIT_SEED_OFFSET[split]
    player = offered.players[policy](env, seed)
    try:
        outcomes = [play_episode(env, player, seed if episode == 0 else None) for episode in range(episodes)]
    finally:
        env.close()
    scores, returns = np.array(outcomes).T
    return summarise(scores, returns, interval_kind(get_suite(run.env).metric))


def run_baseline(run: RunConfig, run_dir: RunDir, policy: str, episodes: int,
                 announce: Callable[[str, EvalResult], None] = lambda split, result: None) -> dict[str, Any]:
    """Evaluate the player on every split and write results.json; its contents."""
    started = time.time()
    results = {}
    for split in SPLIT_NAMES:
        results[split] = evaluate_player(run, policy, split, episodes)
        announce(split, results[split])
    contents = {
        "env": run.env, "method": f"scripted-{policy}", "seed": run.seed, "config": run.preset,
        "metric": get_suite(run.env).metric, "env_steps": 0, "wall_s": round(time.time() - started, 1), "best_version": None,
        "score": _per_split(results, "score"),
        "interval": results[SPLIT_NAMES[0]].interval,
        "ci95": _per_split(results, "ci95"),
        "ci95_low": _per_split(results, "low"),
        "ci95_high": _per_split(results, "high"),
        "episodes": _per_split(results, "episodes"),
    }
    run_dir.write_results(contents)
    return contents


def _per_split(results: Mapping[str, EvalResult], field: str) -> dict[str, float]:
    return {name: round(getattr(result, field), 4) for name, result in results.items()}
