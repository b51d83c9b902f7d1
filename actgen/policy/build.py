"""Building the policy a run trains, the same way in every service."""

from __future__ import annotations

from actgen.config import RunConfig
from actgen.envs.vector import VectorEnv
from actgen.policy.utility import UtilityPolicy


def make_policy(run: RunConfig, env: VectorEnv, embedding_dim: int) -> UtilityPolicy:
    return UtilityPolicy(
        env.observation_space,
        embedding_dim,
        run.policy,
        param_dim=env.param_dim,
        stop_choice=env.stop_choice,
        normalize_observations=run.ppo.normalize_observations,
        seed=run.seed,
    )
