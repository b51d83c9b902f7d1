"""Train / validation / test splits: the paper's grid-world split, membership codes, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.gridworld.suite import SUITE
from actgen.errors import UserError
from actgen.splits import OUTSIDE, TEST, TRAIN, VAL, Splits, random_splits, reference_splits

SHARED_SPLITS = Path(__file__).resolve().parents[2] / "shared" / "reference" / "splits"


def test_reference_grid_split_is_512_256_256_disjoint_and_covers_every_action():
    splits = reference_splits("grid_rnd")
    assert (len(splits.train), len(splits.val), len(splits.test)) == (512, 256, 256)
    joined = np.concatenate([splits.train, splits.val, splits.test])
    np.testing.assert_array_equal(np.sort(joined), np.arange(1024))
    assert all(ids.dtype == np.int64 for ids in (splits.train, splits.val, splits.test))


@pytest.mark.skipif(not SHARED_SPLITS.is_dir(), reason="the shared reference material is not beside the checkout")
def test_packaged_grid_split_is_the_papers():
    splits = reference_splits("grid_rnd")
    np.testing.assert_array_equal(splits.train, np.load(SHARED_SPLITS / "grid_rnd_train.npy"))
    held_out = np.load(SHARED_SPLITS / "grid_rnd_test.npy")
    np.testing.assert_array_equal(np.sort(np.concatenate([splits.val, splits.test])), np.sort(held_out))


def test_validation_fraction_cuts_the_held_out_actions():
    quarter = reference_splits("grid_rnd", validation_fraction=0.25)
    half = reference_splits("grid_rnd")
    assert (len(quarter.val), len(quarter.test)) == (128, 384)
    # the same shuffle of the held-out list, cut at another place
    np.testing.assert_array_equal(np.concatenate([quarter.val, quarter.test]), np.concatenate([half.val, half.test]))


def test_membership_codes_and_their_inverse():
    splits = Splits(train=np.array([4, 0]), val=np.array([2]), test=np.array([5, 1]))
    membership = splits.membership(7)
    assert membership.tolist() == [TRAIN, TEST, VAL, OUTSIDE, TRAIN, TEST, OUTSIDE]
    assert (TRAIN, VAL, TEST, OUTSIDE) == (0, 1, 2, -1)
    again = Splits.from_membership(membership)
    assert [sorted(again.ids(name)) for name in ("train", "val", "test")] == [[0, 4], [2], [1, 5]]


def test_an_action_in_two_splits_is_refused():
    with pytest.raises(ValueError, match="more than one split"):
        Splits(train=np.array([0, 1]), val=np.array([1]), test=np.array([2]))


def test_save_and_load_round_trip(tmp_path):
    splits = reference_splits("grid_rnd")
    splits.save(tmp_path / "splits.npz")
    loaded = Splits.load(tmp_path / "splits.npz")
    for name in ("train", "val", "test"):
        np.testing.assert_array_equal(loaded.ids(name), splits.ids(name))
        assert loaded.ids(name).dtype == np.int64


def truncated_copy(path: Path) -> None:
    reference_splits("grid_rnd").save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def without_test_split(path: Path) -> None:
    np.savez(path, train=np.arange(3), val=np.arange(3, 5))


def one_array_not_an_archive(path: Path) -> None:
    with path.open("wb") as stream:
        np.save(stream, np.arange(3))


def overlapping(path: Path) -> None:
    np.savez(path, train=np.arange(3), val=np.arange(2, 5), test=np.arange(5, 6))


@pytest.mark.parametrize(
    "write",
    [
        truncated_copy,
        without_test_split,
        one_array_not_an_archive,
        overlapping,
        lambda path: path.write_bytes(b""),
        lambda path: path.write_text("junk"),
    ],
    ids=["truncated", "missing-split", "npy-not-npz", "overlapping", "empty", "junk"],
)
def test_a_corrupt_splits_file_is_a_user_error(tmp_path, write):
    path = tmp_path / "splits.npz"
    write(path)
    with pytest.raises(UserError, match="splits.npz") as error:
        Splits.load(path)
    assert "\n" not in str(error.value)


def test_a_missing_splits_file_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no splits at .*absent.npz: run `actgen embed` first"):
        Splits.load(tmp_path / "absent.npz")


def test_random_split_is_seeded_and_a_partition():
    one, again, other = random_splits(1024, 0.5, 0.25, 7), random_splits(1024, 0.5, 0.25, 7), random_splits(1024, 0.5, 0.25, 8)
    assert (len(one.train), len(one.val), len(one.test)) == (512, 256, 256)
    np.testing.assert_array_equal(np.sort(np.concatenate([one.train, one.val, one.test])), np.arange(1024))
    np.testing.assert_array_equal(one.train, again.train)
    assert not np.array_equal(np.sort(one.train), np.sort(other.train))


def test_grid_suite_uses_the_reference_split_by_default_and_the_run_seed_otherwise():
    default = SUITE.splits(load_config("gridworld", "smoke"))
    np.testing.assert_array_equal(default.train, reference_splits("grid_rnd").train)
    random = SUITE.splits(load_config("gridworld", "smoke", ["gridworld.split=random"], seed=9))
    np.testing.assert_array_equal(random.train, random_splits(1024, 0.5, 0.25, 9).train)
