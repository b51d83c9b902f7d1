"""Reference points for the recommender's CTR: what simple policies score on each split.

    python benchmarks/recommender_baselines.py [--episodes 5000] [--seed 0]

Each split is played with its set size (train 500, validation and test 50), one episode per
user (so short episodes are not over-counted), by three policies that need no training:
- random: a uniform choice from the set;
- oracle β: the product whose β is closest in direction to the user's interests, argmax β·ω (what
  the observation and the 16-d representation could tell at best, μ unseen);
- oracle: the highest click probability, argmax β·ω + μ (the true affinity, μ included).
Prints mean episode CTR with a 95% interval. A trained policy should land between random and
the oracles; the paper's figures are test 0.197 (β) and 0.42 (β and μ).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from actgen.envs.action_sets import UniformSets
from actgen.envs.recommender.env import RecommenderVector
from actgen.splits import reference_splits

SET_SIZES = {"train": 500, "val": 50, "test": 50}
Policy = Callable[[RecommenderVector, np.random.Generator], np.ndarray]


def random_choice(env: RecommenderVector, rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, env.set_size, env.num_envs)


def oracle_beta(env: RecommenderVector, rng: np.random.Generator) -> np.ndarray:
    beta = env.users.products.beta[env.action_sets]  # [N, K, 16]
    return np.einsum("nkd,nd->nk", beta, env.users.omega).argmax(axis=1)


def oracle(env: RecommenderVector, rng: np.random.Generator) -> np.ndarray:
    products = env.users.products
    affinity = np.einsum("nkd,nd->nk", products.beta[env.action_sets], env.users.omega) + products.mu[env.action_sets]
    return affinity.argmax(axis=1)


POLICIES: dict[str, Policy] = {"random": random_choice, "oracle β": oracle_beta, "oracle": oracle}


def first_episode_scores(env: RecommenderVector, policy: Policy, seed: int) -> np.ndarray:
    """The score of every user's first episode."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    scores = np.full(env.num_envs, np.nan)
    while np.isnan(scores).any():
        for episode in env.step(policy(env, rng)).episodes:
            if np.isnan(scores[episode.env_index]):
                scores[episode.env_index] = episode.score
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000, help="users (episodes) per split and policy")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    splits = reference_splits("reco_rnd")
    print(f"recommender CTR, {args.episodes} episodes per cell, mean ± 95% interval")
    for name, policy in POLICIES.items():
        cells = []
        for split, set_size in SET_SIZES.items():
            env = RecommenderVector(args.episodes, UniformSets(splits.ids(split), set_size))
            scores = first_episode_scores(env, policy, args.seed)
            half_width = 1.96 * scores.std(ddof=1) / np.sqrt(len(scores))
            cells.append(f"{split} (K={set_size}) {scores.mean():.3f} ± {half_width:.3f}")
        print(f"  {name:<9} " + "   ".join(cells))


if __name__ == "__main__":
    main()
