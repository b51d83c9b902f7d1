"""Where torch computes (actgen/devices.py): the GPU when there is one, the CPU otherwise, and a
device that cannot be had refused with one line."""

from __future__ import annotations

import pytest
import torch

from actgen.devices import resolve_device
from actgen.errors import UserError


def test_auto_picks_the_gpu_when_there_is_one_and_the_cpu_otherwise():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_a_gpu_asked_for_on_a_machine_without_one_is_refused_with_one_line():
    with pytest.raises(UserError, match="no CUDA GPU is available") as refused:
        resolve_device("cuda:0")
    assert "\n" not in str(refused.value)


def test_an_unknown_device_is_refused_with_one_line():
    with pytest.raises(UserError, match="unknown torch device 'tpu-ish'"):
        resolve_device("tpu-ish")
