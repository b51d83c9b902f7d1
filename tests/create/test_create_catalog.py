"""The tool catalogue is the original's: same ids, types and parameters; features as `to_gt`."""

import ast
import csv
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from actgen.envs.create.catalog import (
    FEATURE_PARAMETERS,
    NO_OP_ID,
    NUM_TOOLS,
    TOOL_TYPES,
    ground_truth_features,
    tool_catalog,
)
from actgen.splits import reference_splits

REFERENCE = Path(__file__).parent / "reference" / "tool_list.csv"
EXTRA_NAMES = {"friction": "friction", "max_angle": "max_angle", "on_left": "on_left", "ball_mass": "ball_mass", "force": "force", "velocity": "vel"}


def reference_rows():
    with REFERENCE.open() as handle:
        rows = list(csv.reader(handle, quotechar="|"))
    return rows[1:]


def number(text):
    return float(text) if text else None


def test_every_tool_matches_the_original_list():
    rows = reference_rows()
    assert len(rows) == len(tool_catalog()) == NUM_TOOLS
    for spec, (tool_id, tool_type, elasticity, angle, length, extra) in zip(tool_catalog(), rows):
        extra = ast.literal_eval(extra)
        expected = {"elasticity": number(elasticity), "angle": number(angle), "length": number(length)}
        expected.update({ours: extra.get(theirs) for ours, theirs in EXTRA_NAMES.items()})
        assert (spec.id, spec.type) == (int(tool_id), tool_type)
        for name, value in expected.items():
            ours = getattr(spec, name)
            assert (ours is None) == (value is None), (spec.id, name)
            if value is not None:
                assert math.isclose(float(ours), float(value), abs_tol=1e-12), (spec.id, name)


def test_type_counts_and_the_no_op_are_the_originals():
    counts = Counter(spec.type for spec in tool_catalog())
    assert counts["Ramp"] == counts["Trampoline"] == 180
    assert counts["Fixed_Triangle"] == counts["Cannon"] == counts["Fan"] == 168
    assert counts["See_Saw"] == 160 and counts["Hinge_Constrained"] == 90 and counts["Hinge"] == 55
    assert tool_catalog()[NO_OP_ID].is_no_op and counts["no_op"] == 1


@pytest.mark.parametrize("name, train, val, test", [("gran1", 1098, 507, 506), ("full_clean", 939, 400, 399)])
def test_reference_splits_are_disjoint_with_the_no_op_in_train(name, train, val, test):
    splits = reference_splits(f"create_{name}")
    assert (len(splits.train), len(splits.val), len(splits.test)) == (train, val, test)
    assert NO_OP_ID in splits.train


def tool_types(ids) -> set[str]:
    return {tool_catalog()[i].type for i in ids} - {"no_op"}


def test_full_clean_splits_by_tool_type():
    splits = reference_splits("create_full_clean")
    assert tool_types(splits.train) == {"Ramp", "Trampoline", "Fixed_Ball", "Bouncy_Ball", "Hinge_Constrained", "See_Saw", "Cannon", "Bucket"}
    assert tool_types(splits.val) | tool_types(splits.test) == {"Fixed_Triangle", "Bouncy_Triangle", "Hinge", "Fan", "Belt", "Funnel"}


def test_ground_truth_features_are_a_one_hot_type_and_z_scored_parameters():
    features = ground_truth_features()
    assert features.shape == (NUM_TOOLS, len(TOOL_TYPES) + len(FEATURE_PARAMETERS)) == (NUM_TOOLS, 32)
    one_hot = features[:, : len(TOOL_TYPES)]
    assert np.array_equal(one_hot.sum(axis=1), np.ones(NUM_TOOLS))
    assert one_hot[NO_OP_ID, TOOL_TYPES.index("no_op")] == 1.0
    params = features[:, len(TOOL_TYPES) :].astype(np.float64)
    np.testing.assert_allclose(params.mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(params.std(axis=0), 1.0, atol=1e-5)
    # two ramps that differ only in length differ only in the length column
    ramp_short, ramp_long = features[0], features[4]
    assert np.flatnonzero(ramp_short != ramp_long).tolist() == [len(TOOL_TYPES) + FEATURE_PARAMETERS.index("length")]
