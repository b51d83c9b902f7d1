"""actgen: reinforcement learning with actions the agent has never seen."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from actgen.trained import TrainedPolicy

__version__ = "0.1.0"


def load(run_dir: str | os.PathLike, weights: str = "best", seed: int | None = None) -> TrainedPolicy:
    """The trained policy of a run directory, to act with (`actgen.trained.TrainedPolicy`): its best
    validated weights ("best") or the learner's latest checkpoint ("latest"). Imported on first
    use, so that `import actgen` stays light."""
    from actgen.trained import load_policy

    return load_policy(run_dir, weights, seed)
