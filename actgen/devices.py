"""Where torch computes: the GPU when there is one, else the CPU."""

import torch

from actgen.errors import UserError


def resolve_device(name: str) -> torch.device:
    """"auto" picks CUDA when available; otherwise the named device ("cpu", "cuda", "cuda:1")."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise UserError(f"unknown torch device {name!r}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device {name!r} asked for, but no CUDA GPU is available")
    return device
