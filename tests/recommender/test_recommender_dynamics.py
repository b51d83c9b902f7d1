"""The click model and the user Markov chain, against numbers worked out by hand from the spec."""

import numpy as np
import pytest

from actgen.envs.recommender import dynamics
from actgen.envs.recommender.dynamics import UserDynamics, catalogue, click_probability

MANY = 200_000
SESSION_LEAVES = 0.01 / 0.26
"""P(an organic session ends with the user leaving) = P(leave) / (P(→ bandit) + P(leave))."""


def assert_frequency(observed: np.ndarray, probability: float) -> None:
    """The fraction of true values is `probability`, within five binomial standard deviations."""
    assert abs(observed.mean() - probability) < 5 * np.sqrt(probability * (1 - probability) / observed.size)


def test_click_probability_matches_hand_computed_values():
    # x = 0: σ(0) = 0.5; 2·0.5 − 2 = −1; σ(−1) = 0.268941; 14·0.268941 − 6 = −2.234820; σ = 0.096667
    # x = 10/3: σ(1) = 0.731059; σ(−0.537883) = 0.368680; σ(−0.838477) = 0.301856
    # x = −10/3: σ(−1) = 0.268941; σ(−1.462117) = 0.188144; σ(−3.365988) = 0.033376
    x = np.array([0.0, 10 / 3, -10 / 3])
    np.testing.assert_allclose(click_probability(x), [0.0966669, 0.3018557, 0.0333755], atol=1e-7)


def test_click_probability_spans_the_specified_range():
    # x → −∞: σ(14·σ(−2) − 6) = σ(−4.331161) = 0.012982; x → +∞: σ(14·σ(0) − 6) = σ(1) = 0.731059
    ends = click_probability(np.array([-1e6, 1e6]))
    np.testing.assert_allclose(ends, [0.0129816, 0.7310586], atol=1e-7)
    x = np.linspace(-50, 50, 1001)
    assert np.all(np.diff(click_probability(x)) > 0)


def test_affinity_uses_the_shown_products_beta_and_mu():
    users = UserDynamics(3)
    products = catalogue()
    shown = np.array([7, 7, 4242])
    users.omega[:] = [2.0 * products.beta[7], -1.0 * products.beta[7], np.zeros(dynamics.LATENT_DIM)]
    expected_affinity = [2.0 + products.mu[7], -1.0 + products.mu[7], products.mu[4242]]
    np.testing.assert_allclose(users.click_probabilities(shown), click_probability(np.array(expected_affinity)))


def test_clicks_happen_at_the_click_probability():
    users = UserDynamics(MANY)
    beta, mu = catalogue().beta[17], catalogue().mu[17]
    users.omega[:] = (3.0 - mu) * beta  # x = β·ω + μ = 3
    click, *_ = users.recommend(np.full(MANY, 17), np.random.default_rng(0))
    assert_frequency(click, float(click_probability(np.array([3.0]))[0]))


def _bandit_users(count: int) -> UserDynamics:
    users = UserDynamics(count)
    users.omega[:] = 0.0
    users.left[:] = False
    return users


@pytest.mark.parametrize(
    ("clicked", "leave_probability", "mean_transitions"),
    [
        # no click: leave directly (0.01), or go organic (0.05) and leave from there (0.01 / 0.26);
        # transitions: the one from bandit, plus 1 / 0.26 expected for an organic session (0.05 of the time)
        (False, 0.01 + 0.05 * 0.01 / 0.26, 1 + 0.05 / 0.26),
        # a click forces an organic session after the first transition, even over a leave
        (True, SESSION_LEAVES, 1 + 1 / 0.26),
    ],
)
def test_after_a_recommendation_users_leave_and_drift_as_the_chain_says(clicked, leave_probability, mean_transitions):
    users = _bandit_users(MANY)
    users.move_on(np.full(MANY, clicked), np.random.default_rng(1))
    assert_frequency(users.left, leave_probability)
    # each transition adds variance (0.1·Δt)² with E[Δt²] = 1 to every coordinate of ω
    np.testing.assert_allclose(np.mean(users.omega**2), dynamics.OMEGA_DRIFT_STD**2 * mean_transitions, rtol=0.02)


def test_drift_draws_a_fresh_time_step_at_every_transition():
    # After a click, n = 1 + L transitions with L ~ Geometric(0.26): E[L] = 3.846, E[L²] = 25.740.
    # A coordinate's move is 0.1·√S·z with S ~ χ²(n), so E[d⁴] = 3·10⁻⁴·E[n² + 2n] = 0.013237;
    # one Δt shared by a whole session would instead give 3·10⁻⁴·E[n²] = 0.010330.
    users = _bandit_users(MANY)
    users.move_on(np.ones(MANY, dtype=bool), np.random.default_rng(2))
    np.testing.assert_allclose(np.mean(users.omega**4), 0.0132373, rtol=0.05)


def test_a_user_who_left_stays_gone_unless_they_click():
    users = UserDynamics(MANY)
    users.left[:] = True
    clicked = np.arange(MANY) % 2 == 0
    users.move_on(clicked, np.random.default_rng(3))
    assert users.left[~clicked].all()
    # a click sends them to an organic session, which may end in leaving again
    assert_frequency(users.left[clicked], SESSION_LEAVES)


def test_new_users_come_from_an_organic_session():
    users = UserDynamics(MANY)
    users.reset(np.ones(MANY, dtype=bool), np.random.default_rng(4))
    assert_frequency(users.left, SESSION_LEAVES)
    # ω ~ N(0, I), then 1 / 0.26 transitions of drift variance 0.01 on average
    np.testing.assert_allclose(np.mean(users.omega**2), 1 + 0.01 / 0.26, rtol=0.01)
    assert (users.steps == 0).all() and (users.clicks == 0).all()


def test_observation_is_the_unit_interest_vector():
    users = UserDynamics(5)
    users.reset(np.ones(5, dtype=bool), np.random.default_rng(5))
    observation = users.observe()
    assert observation.dtype == np.float32 and observation.shape == (5, dynamics.LATENT_DIM)
    np.testing.assert_allclose(np.linalg.norm(observation, axis=1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(observation * np.linalg.norm(users.omega, axis=1, keepdims=True), users.omega, rtol=1e-6)


def test_catalogue_is_fixed_unit_norm_and_shared():
    products = catalogue()
    assert products is catalogue(dynamics.DEFAULT_CATALOGUE_SEED)
    assert products.beta.shape == (dynamics.NUM_PRODUCTS, dynamics.LATENT_DIM)
    np.testing.assert_allclose(np.linalg.norm(products.beta, axis=1), 1.0)
    assert abs(products.mu.std() - dynamics.MU_STD) < 0.1
    assert not products.beta.flags.writeable and not products.mu.flags.writeable
    assert not np.allclose(catalogue(7).mu, products.mu)


def test_catalogue_features_append_mu_on_request():
    products = catalogue()
    plain, with_mu = products.features(False), products.features(True)
    assert plain.dtype == with_mu.dtype == np.float32
    assert plain.shape == (10_000, 16) and with_mu.shape == (10_000, 17)
    np.testing.assert_array_equal(with_mu[:, :16], plain)
    np.testing.assert_allclose(with_mu[:, 16], products.mu, rtol=1e-6)


TRANSITIONS = np.array([[0.74, 0.25, 0.01], [0.05, 0.94, 0.01], [0.0, 0.0, 1.0]])
"""The spec's chain, rows and columns (organic, bandit, left)."""
ORGANIC, BANDIT, LEFT = 0, 1, 2


def literal_episodes(num_users: int, max_steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Episode lengths and CTRs of users shown random products, simulated one transition at a time.

    The reference's procedure written out plainly: every user starts organic and browses until
    bandit or left; each recommendation draws a click, one transition (a click overrides it with
    organic), then organic transitions until bandit or left; ω drifts by N(0, (0.1·Δt)²) at each.
    """
    products = catalogue()
    omega = rng.normal(size=(num_users, dynamics.LATENT_DIM))
    state = np.full(num_users, ORGANIC)

    def transition(moving: np.ndarray) -> None:
        cumulative = TRANSITIONS[state[moving]].cumsum(axis=1)
        state[moving] = (rng.random((moving.sum(), 1)) > cumulative).sum(axis=1)
        dt = np.abs(rng.normal(size=(moving.sum(), 1)))
        omega[moving] += 0.1 * dt * rng.normal(size=(moving.sum(), dynamics.LATENT_DIM))

    def browse() -> None:
        while (state == ORGANIC).any():
            transition(state == ORGANIC)

    browse()
    playing = np.ones(num_users, dtype=bool)
    lengths = np.zeros(num_users, dtype=np.int64)
    clicks = np.zeros(num_users, dtype=np.int64)
    while playing.any():
        shown = rng.integers(0, dynamics.NUM_PRODUCTS, num_users)
        affinity = np.einsum("nk,nk->n", products.beta[shown], omega) + products.mu[shown]
        click = playing & (rng.random(num_users) < click_probability(affinity))
        transition(playing)
        state[click] = ORGANIC
        browse()
        lengths += playing
        clicks += click
        playing &= (state != LEFT) & (lengths < max_steps)
    return lengths, clicks / lengths


def closed_form_episodes(num_users: int, max_steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The same experiment with UserDynamics."""
    users = UserDynamics(num_users, max_steps)
    users.reset(np.ones(num_users, dtype=bool), rng)
    lengths = np.zeros(num_users, dtype=np.int64)
    scores = np.zeros(num_users)
    playing = np.ones(num_users, dtype=bool)
    while playing.any():
        _, terminated, truncated, _ = users.recommend(rng.integers(0, dynamics.NUM_PRODUCTS, num_users), rng)
        ending = playing & (terminated | truncated)
        lengths[ending], scores[ending] = users.steps[ending], users.scores()[ending]
        playing &= ~ending
    return lengths, scores


def test_closed_form_sessions_match_a_transition_by_transition_simulation():
    users, max_steps = 20_000, 60
    literal = literal_episodes(users, max_steps, np.random.default_rng(10))
    closed = closed_form_episodes(users, max_steps, np.random.default_rng(11))
    for statistic in (
        lambda lengths, scores: lengths == 1,  # mostly users who left in their opening session
        lambda lengths, scores: lengths == max_steps,
        lambda lengths, scores: lengths,
        lambda lengths, scores: scores,
    ):
        a, b = statistic(*literal).astype(np.float64), statistic(*closed).astype(np.float64)
        standard_error = np.sqrt(a.var() / a.size + b.var() / b.size)
        assert abs(a.mean() - b.mean()) < 5 * standard_error
