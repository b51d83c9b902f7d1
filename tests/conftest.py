"""Fixtures shared by the test files."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from actgen.datasets import CACHE_VARIABLE
from actgen.envs.gridworld.dynamics import RIVER_INDICES, SIZE
from bus_run import shared_run  # noqa: F401  (one distributed run, shared by test_faults.py and test_fuzz.py)


@pytest.fixture(scope="session", autouse=True)
def session_dataset_cache(tmp_path_factory):
    """The datasets that runs in the tests generate are cached for this session only (and the
    processes they start inherit it), never in the user's cache."""
    patch = pytest.MonkeyPatch()
    patch.setenv(CACHE_VARIABLE, str(tmp_path_factory.mktemp("dataset-cache")))
    yield
    patch.undo()


@pytest.fixture(scope="session")
def all_layouts() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every grid-world layout: (vertical, river index, opening) arrays over all 6 rivers x 7 openings."""
    combos = list(itertools.product((True, False), RIVER_INDICES, range(1, SIZE - 1)))
    vertical, river, opening = (np.array(column) for column in zip(*combos))
    return vertical, river, opening


@pytest.fixture
def one_torch_thread():
    """Torch on one thread for the test: float sums split over threads vary from call to call, and
    on a shared machine a second thread mostly waits for the first."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
