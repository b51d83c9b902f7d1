"""Fixtures shared by the test files."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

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


def pytest_configure(config: pytest.Config) -> None:
    """Torch in the test process runs on one thread (the services the tests start set their own,
    as in a run; a test that wants more asks for them). Float sums split over threads vary from
    call to call, and on a busy machine a second thread mostly waits: with two, a tiny HVAE's 150
    epochs took 300 s beside a training run, with one 4 to 10 s."""
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def torch_back_on_one_thread():
    """After each test, one thread again: an in-process `actgen embed` sets the run's own."""
    yield
    torch.set_num_threads(1)
