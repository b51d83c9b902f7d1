"""Configuration of the recommender environment (spec: recommender.md)."""

from typing import Literal

from pydantic import NonNegativeInt, PositiveInt

from actgen.envs.recommender.dynamics import DEFAULT_CATALOGUE_SEED, DEFAULT_MAX_STEPS
from actgen.section import Section


class RecommenderConfig(Section):
    split: Literal["reference", "random"] = "reference"
    """The paper's split of the products (5,000 / 2,500 / 2,500), or a random one seeded by the run."""
    catalogue_seed: NonNegativeInt = DEFAULT_CATALOGUE_SEED
    """Seed of the products' (β, μ); the default draws the reference's catalogue exactly."""
    max_steps: PositiveInt = DEFAULT_MAX_STEPS
    """Recommendations before the episode is truncated (if the user has not left)."""
    include_mu: bool = False
    """Append each product's hidden offset μ to its representation (17-d instead of β's 16)."""
