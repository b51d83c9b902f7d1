"""RecoGym-style users in numpy, vectorised over many users (spec recommender.md; reference §6.2).

Each product has a unit latent vector β and a hidden offset μ; each user has a latent interest
vector ω. Shown product a, the user clicks with probability `click_probability(β_a·ω + μ_a)`.
Between recommendations the user moves along a Markov chain over organic (browsing on their own,
unseen by the agent), bandit (shown a recommendation) and left; ω drifts at every transition.

The agent acts once per bandit event. The organic sessions between two recommendations are not
simulated transition by transition but drawn in closed form, which is exact in distribution
because nothing inside them is observed (docs/recommender.md derives it):

- an organic session lasts L ~ Geometric(P(organic → bandit) + P(leave)) transitions and ends in
  "left" with probability P(leave) / (P(organic → bandit) + P(leave)), otherwise in bandit;
- n transitions move ω by the sum of n draws N(0, (σ_ω·Δtᵢ)² I) with Δtᵢ = |N(0, 1)|, which is
  σ_ω·√S·z with S ~ χ²(n) and z ~ N(0, I): one χ² and one normal vector per user, whatever n.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

NUM_PRODUCTS = 10_000
LATENT_DIM = 16
"""K, the size of β and ω (the reference's --reco-prod-dim)."""
DEFAULT_CATALOGUE_SEED = 123
"""RecoGym's static RandomState(123), from which the reference draws its products."""
MU_STD = 3.0
"""Standard deviation of the hidden offset μ (RecoGym's sigma_mu_organic)."""
OMEGA_INITIAL_STD = 1.0
"""A new user's ω ~ N(0, OMEGA_INITIAL_STD² I) (RecoGym's sigma_omega_initial)."""
OMEGA_DRIFT_STD = 0.1
"""σ_ω: every transition moves ω by N(0, (σ_ω·Δt)² I) (RecoGym's sigma_omega)."""
DEFAULT_MAX_STEPS = 100
"""Recommendations per episode before truncation (the reference's --reco-max-steps)."""

# The Markov chain of RecoGym's defaults: the probability of each move per transition.
ORGANIC_TO_BANDIT = 0.25
BANDIT_TO_ORGANIC = 0.05
LEAVE = 0.01
"""From organic and from bandit alike; "left" is absorbing."""
ORGANIC_EXIT = ORGANIC_TO_BANDIT + LEAVE
"""Probability per transition that an organic session ends."""

# ctr = σ(OUTER_SCALE·σ(MIDDLE_SCALE·σ(INNER_SCALE·x) − MIDDLE_SHIFT) − OUTER_SHIFT): RecoGym's
# squashing function `ff` with its first constant raised from 5 to 14, as in the reference.
CTR_INNER_SCALE = 0.3
CTR_MIDDLE_SCALE = 2.0
CTR_MIDDLE_SHIFT = 2.0
CTR_OUTER_SCALE = 14.0
CTR_OUTER_SHIFT = 6.0


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 + 0.5 * np.tanh(0.5 * x)  # the logistic function, without exp's overflow


def click_probability(affinity: np.ndarray) -> np.ndarray:
    """The click-through rate of a recommendation with affinity x = β_a·ω + μ_a: in (0.0130, 0.7311)."""
    inner = _sigmoid(CTR_INNER_SCALE * np.asarray(affinity, dtype=np.float64))
    middle = _sigmoid(CTR_MIDDLE_SCALE * inner - CTR_MIDDLE_SHIFT)
    return _sigmoid(CTR_OUTER_SCALE * middle - CTR_OUTER_SHIFT)


@dataclass(frozen=True)
class Catalogue:
    """Every product's latent vector β (unit rows, float64 [P, K]) and hidden offset μ (float64 [P])."""

    beta: np.ndarray
    mu: np.ndarray

    def features(self, include_mu: bool) -> np.ndarray:
        """The products' given representation: β, or [β ; μ] — float32 [P, K] or [P, K + 1]."""
        columns = [self.beta, self.mu[:, None]] if include_mu else [self.beta]
        return np.concatenate(columns, axis=1).astype(np.float32)


def catalogue(seed: int = DEFAULT_CATALOGUE_SEED) -> Catalogue:
    """The products drawn from `seed`, built once per process (the arrays are read-only)."""
    return _drawn_catalogue(int(seed))


@functools.cache
def _drawn_catalogue(seed: int) -> Catalogue:
    """Drawn with numpy's legacy RandomState in RecoGym's order (Γ, then μ), so that the default seed
    gives exactly the reference's products; β is Γ with its rows scaled to unit norm.
    """
    generator = np.random.RandomState(seed)
    gamma = generator.normal(size=(NUM_PRODUCTS, LATENT_DIM))
    mu = generator.normal(0.0, MU_STD, size=NUM_PRODUCTS)
    beta = gamma / np.linalg.norm(gamma, axis=1, keepdims=True)
    beta.setflags(write=False)
    mu.setflags(write=False)
    return Catalogue(beta=beta, mu=mu)


class UserDynamics:
    """The state of `num_users` users and the rules by which they respond and move on."""

    def __init__(self, num_users: int, max_steps: int = DEFAULT_MAX_STEPS, catalogue_seed: int = DEFAULT_CATALOGUE_SEED):
        self.num_users = num_users
        self.max_steps = max_steps
        self.products = catalogue(catalogue_seed)
        self.omega = np.zeros((num_users, LATENT_DIM), dtype=np.float64)
        self.left = np.zeros(num_users, dtype=bool)
        """Whether the user has left (the chain's absorbing state); otherwise they await a recommendation."""
        self.steps = np.zeros(num_users, dtype=np.int64)
        self.clicks = np.zeros(num_users, dtype=np.int64)

    def reset(self, mask: np.ndarray, rng: np.random.Generator) -> None:
        """New users where `mask` is true: ω ~ N(0, I), then their opening organic session."""
        count = int(np.count_nonzero(mask))
        omega = rng.normal(0.0, OMEGA_INITIAL_STD, size=(count, LATENT_DIM))
        transitions, left = _organic_sessions(count, rng)
        self.omega[mask] = omega + _drift(transitions, rng)
        self.left[mask] = left
        self.steps[mask] = 0
        self.clicks[mask] = 0

    def click_probabilities(self, product_ids: np.ndarray) -> np.ndarray:
        """Each user's probability of clicking on the product shown to them: float64 [N]."""
        beta = self.products.beta[product_ids]
        affinity = np.einsum("nk,nk->n", beta, self.omega) + self.products.mu[product_ids]
        return click_probability(affinity)

    def recommend(self, product_ids: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """Show one product to every user and move them on: (click, terminated, truncated, ctr).

        `terminated` is true where the user left, `truncated` where they reached `max_steps`
        without leaving, and `ctr` is the click probability each user had.
        """
        ctr = self.click_probabilities(product_ids)
        click = rng.random(self.num_users) < ctr
        self.move_on(click, rng)
        self.steps += 1
        self.clicks += click
        terminated = self.left.copy()
        truncated = ~terminated & (self.steps >= self.max_steps)
        return click, terminated, truncated, ctr

    def move_on(self, click: np.ndarray, rng: np.random.Generator) -> None:
        """The transitions after a recommendation, up to the user's next bandit event (or their leaving).

        One transition of the chain from the user's state; a click overrides its outcome with
        organic (RecoGym: clicks are followed by organic sessions, even for a user who was
        leaving); an organic outcome is followed by a whole organic session.
        """
        draw = rng.random(self.num_users)
        organic = click | (~self.left & (draw < BANDIT_TO_ORGANIC))
        leaves = self.left | ((draw >= BANDIT_TO_ORGANIC) & (draw < BANDIT_TO_ORGANIC + LEAVE))
        session_transitions, session_left = _organic_sessions(self.num_users, rng)
        transitions = np.where(organic, 1 + session_transitions, 1)
        self.left = np.where(organic, session_left, leaves)
        self.omega += _drift(transitions, rng)

    def observe(self) -> np.ndarray:
        """What the agent sees: each user's ω / ‖ω‖, float32 [N, K]."""
        return (self.omega / np.linalg.norm(self.omega, axis=1, keepdims=True)).astype(np.float32)

    def scores(self) -> np.ndarray:
        """Each episode's click-through rate so far: clicks per recommendation (0 before the first)."""
        return self.clicks / np.maximum(self.steps, 1)


def _organic_sessions(count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`count` organic sessions: their lengths in transitions (≥ 1) and whether each ended with the user leaving."""
    transitions = rng.geometric(ORGANIC_EXIT, size=count)
    left = rng.random(count) < LEAVE / ORGANIC_EXIT
    return transitions, left


def _drift(transitions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The total move of ω over each user's `transitions` (≥ 1) transitions: float64 [N, K]."""
    scale = OMEGA_DRIFT_STD * np.sqrt(rng.chisquare(transitions))
    return scale[:, None] * rng.standard_normal((len(transitions), LATENT_DIM))
