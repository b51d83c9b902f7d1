"""Fixed-length rollouts: what an actor collects and sends, and what the learner trains on.

A rollout holds T steps of N envs. Action sets are stored once each in `set_table` and
referenced per step by `set_index`, so a rollout carries ids, not embeddings; the learner looks
the embeddings up. `logp` are the behaviour policy's log-probabilities (for the PPO ratio under
policy lag). Where an episode was truncated, the observation it reached is in `truncated_obs`
(row-major over the truncated steps), so the learner can bootstrap its value.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from actgen.envs.vector import EpisodeSummary, VectorEnv
from actgen.message import FlatMessage

Act = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""(observations [N, ...], action sets [N, K]) -> (choice [N], params [N, P], log-probability [N]);
the env's parameters are the first columns of `params` (`ActionHead.own_params`)."""


@dataclass
class Rollout(FlatMessage):
    """One rollout, as the actor sends it (`actgen.bus.schemas.ROLLOUT`: every field is one of the message's)."""

    actor: str
    sequence: int
    version: int
    model_id: str
    obs: np.ndarray
    last_obs: np.ndarray
    truncated_obs: np.ndarray
    set_table: np.ndarray
    set_index: np.ndarray
    choice: np.ndarray
    params: np.ndarray
    logp: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    incarnation: str
    """The learner start whose weights (of `version`) collected it."""

    @property
    def env_steps(self) -> int:
        return int(self.choice.size)

    def digest(self) -> bytes:
        """What tells a copy of this rollout (an actor's resend) from another one: a hash of who
        collected it and of what was sampled, which two collections share with no real chance."""
        content = hashlib.blake2b(f"{self.actor}/{self.incarnation}/{self.version}/{self.sequence}".encode(), digest_size=16)
        for array in (self.choice, self.params, self.logp, self.reward):
            content.update(np.ascontiguousarray(array).tobytes())
        return content.digest()

    def action_sets(self) -> np.ndarray:
        """The set of every step, [T, N, K]."""
        return self.set_table[self.set_index]


@dataclass(frozen=True)
class EpisodeReport:
    """A finished episode as an actor reports it (`actgen.bus.schemas.EPISODE`): which actor, with
    the weights of which version."""

    actor: str
    version: int
    episode: EpisodeSummary

    def to_body(self) -> dict[str, Any]:
        return {"actor": self.actor, "version": self.version, **{f.name: getattr(self.episode, f.name) for f in fields(EpisodeSummary)}}

    @classmethod
    def from_body(cls, body: Mapping[str, Any]) -> EpisodeReport:
        return cls(body["actor"], body["version"], EpisodeSummary(**{f.name: body[f.name] for f in fields(EpisodeSummary)}))


class RolloutCollector:
    """Steps a vector env for fixed-length rollouts, carrying its state from one rollout to the next."""

    def __init__(self, env: VectorEnv, steps: int, actor: str, seed: int):
        self.env = env
        self.steps = steps
        self.actor = actor
        self.sequence = 0
        self.obs = env.reset(seed)

    def collect(self, act: Act, version: int, model_id: str, incarnation: str) -> tuple[Rollout, list[EpisodeSummary]]:
        """The next rollout, acting with the weights of `version` of learner start `incarnation`
        (for embeddings `model_id`), and the episodes that ended in it."""
        env, steps = self.env, self.steps
        obs = np.empty((steps, *self.obs.shape), dtype=self.obs.dtype)
        choice = np.empty((steps, env.num_envs), dtype=np.int64)
        params: list[np.ndarray] = []
        logp = np.empty((steps, env.num_envs), dtype=np.float32)
        reward = np.empty((steps, env.num_envs), dtype=np.float32)
        terminated = np.empty((steps, env.num_envs), dtype=bool)
        truncated = np.empty((steps, env.num_envs), dtype=bool)
        set_index = np.empty((steps, env.num_envs), dtype=np.int32)
        table = list(env.action_sets.copy())
        current = np.arange(env.num_envs, dtype=np.int32)
        truncated_obs, episodes = [], []
        for t in range(steps):
            obs[t] = self.obs
            set_index[t] = current
            choice[t], step_params, logp[t] = act(self.obs, env.action_sets)
            params.append(step_params)
            result = env.step(choice[t], env.head.own_params(step_params))
            reward[t], terminated[t], truncated[t] = result.reward, result.terminated, result.truncated
            truncated_obs.extend(result.final_obs[result.truncated])
            for episode in result.episodes:
                current[episode.env_index] = len(table)
                table.append(env.action_sets[episode.env_index].copy())
            episodes.extend(result.episodes)
            self.obs = result.obs
        rollout = Rollout(
            actor=self.actor,
            sequence=self.sequence,
            version=version,
            model_id=model_id,
            obs=obs,
            last_obs=self.obs.copy(),
            truncated_obs=np.asarray(truncated_obs, dtype=self.obs.dtype).reshape(-1, *self.obs.shape[1:]),
            set_table=np.stack(table),
            set_index=set_index,
            choice=choice,
            params=np.stack(params).astype(np.float32, copy=False),
            logp=logp,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            incarnation=incarnation,
        )
        self.sequence += 1
        return rollout, episodes


class RolloutPacer:
    """How many rollouts an actor may collect before it needs newer weights (its turns).

    The learner trains on one rollout per actor per version, so each newer version it publishes
    gives an actor one turn, and an actor holds at most `ahead` turns: a slow actor cannot save
    turns up and then flood the learner with rollouts that would go stale. A learner's first
    weights give all `ahead` turns. With `ahead` 1 an actor waits for every version; with 2 it
    collects its next rollout while the learner trains on its last one, which the learner then
    trains on one version late.
    """

    def __init__(self, ahead: int):
        self.ahead = ahead
        self.turns = 0

    def adopt(self, previous_version: int, version: int) -> None:
        """Newer weights were taken; `previous_version` is -1 for a learner start's first ones."""
        self.turns = self.ahead if previous_version < 0 else min(self.ahead, self.turns + version - previous_version)

    def may_collect(self) -> bool:
        return self.turns > 0

    def collected(self) -> None:
        self.turns -= 1
