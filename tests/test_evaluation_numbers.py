"""The figures of an evaluation: Wilson and normal intervals, and fresh final validation episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actgen.policy.evaluate import SELECTION_SEED_OFFSET, SPLIT_SEED_OFFSET, SplitEvaluator, interval_kind, summarise, wilson_interval
from rl_helpers import ground_truth_table, policy_for, policy_tensors, smoke_config


def test_wilson_interval_matches_the_formula_worked_by_hand():
    # 8 successes in 10 trials, z = 1.96: z^2 = 3.8416, centre (0.8 + 0.19208) / 1.38416 = 0.716738,
    # spread 1.96 / 1.38416 * sqrt(0.016 + 0.009604) = 1.416022 * 0.160012 = 0.226581
    low, high = wilson_interval(0.8, 10, z=1.96)
    assert low == pytest.approx(0.716738 - 0.226581, abs=1e-5)
    assert high == pytest.approx(0.716738 + 0.226581, abs=1e-5)
    assert (low, high) == pytest.approx((0.4902, 0.9434), abs=1e-4)  # the textbook figures for 8 / 10


def test_an_all_success_or_all_failure_split_still_has_a_width():
    """The normal interval of 0/1 scores that are all equal is [p, p]; Wilson's is not."""
    for outcome in (0.0, 1.0):
        scores = np.full(100, outcome)
        result = summarise(scores, scores, "wilson")
        assert result.ci95 > 0.01 and result.low <= outcome <= result.high
        assert 0.0 <= result.low and result.high <= 1.0
        assert summarise(scores, scores, "normal").ci95 == 0.0
    low, high = wilson_interval(1.0, 100)
    assert high == 1.0 and low == pytest.approx(100 / (100 + 1.959964**2), abs=1e-9)


def test_the_normal_interval_is_the_mean_plus_or_minus_z_standard_errors():
    scores = np.array([0.1, 0.4, 0.2, 0.5, 0.3])
    result = summarise(scores, scores, "normal")
    half = 1.959964 * np.std(scores, ddof=1) / math.sqrt(len(scores))
    assert (result.score, result.ci95, result.low, result.high) == pytest.approx((0.3, half, 0.3 - half, 0.3 + half))
    assert result.interval == "normal"


def test_success_rates_get_wilson_and_other_metrics_the_normal_interval():
    assert interval_kind("success") == "wilson"
    assert interval_kind("ctr") == interval_kind("height") == "normal"


def test_final_validation_episodes_are_not_the_selection_episodes():
    run = smoke_config()
    table = ground_truth_table(run)
    evaluator = SplitEvaluator(run, table)
    weights = policy_tensors(policy_for(run, table))
    assert SELECTION_SEED_OFFSET not in SPLIT_SEED_OFFSET.values()
    selection, final = evaluator.select(weights, 48), evaluator(weights, "val", 48)
    assert selection.episode_return != final.episode_return, "the final validation ran the selection's episodes again"
    assert evaluator.interval == "wilson" and final.interval == "wilson"
    # each is reproducible by itself, whatever ran before (`actgen eval --split val` reproduces results.json)
    assert SplitEvaluator(run, table)(weights, "val", 48) == final
    assert SplitEvaluator(run, table).select(weights, 48) == selection
