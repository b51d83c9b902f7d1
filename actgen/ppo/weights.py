"""One version of the policy's weights, as the learner publishes it and actors and evaluators take it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actgen.message import FlatMessage


@dataclass(frozen=True)
class PolicyWeights(FlatMessage):
    """The weights message (`actgen.bus.schemas.WEIGHTS`: every field is one of the message's)."""

    incarnation: str
    """The learner start that made them: versions count within one start."""
    version: int
    model_id: str
    """The embeddings the policy was trained with."""
    env_steps: int
    """Env steps trained on, over every start of the learner."""
    final: bool
    """Whether training is over: these are the run's last weights."""
    published_at: float
    """When the learner published them (`time.time()`), for the latency actors report."""
    tensors: dict[str, np.ndarray]
