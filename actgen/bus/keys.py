"""Key expressions of the bus contract (spec system.md): everything lives under `actgen/<run_id>/`."""

from __future__ import annotations

import re

SAFE_CHUNK = re.compile(r"^[A-Za-z0-9_.-]+$")
"""What a run id, service or instance name may be: one key chunk without wildcards or slashes."""


def check_chunk(value: str, what: str) -> str:
    if not SAFE_CHUNK.match(value):
        raise ValueError(f"{what} {value!r} must be letters, digits, '_', '.' or '-'")
    return value


class Keys:
    """The keys of one run."""

    def __init__(self, run_id: str):
        self.run_id = check_chunk(run_id, "run id")
        self.root = f"actgen/{run_id}"

    @property
    def everything(self) -> str:
        return f"{self.root}/**"

    @property
    def embeddings(self) -> str:
        return f"{self.root}/embeddings"

    @property
    def weights(self) -> str:
        return f"{self.root}/weights"

    def rollouts(self, actor_id: str = "*") -> str:
        return f"{self.root}/rollouts/{actor_id}"

    def episodes(self, actor_id: str = "*") -> str:
        return f"{self.root}/episodes/{actor_id}"

    def frames(self, actor_id: str = "*") -> str:
        return f"{self.root}/frames/{actor_id}"

    def metrics(self, service: str = "*", instance: str = "*") -> str:
        return f"{self.root}/metrics/{service}/{instance}"

    def eval(self, split: str = "*") -> str:
        return f"{self.root}/eval/{split}"

    @property
    def control(self) -> str:
        return f"{self.root}/control"

    def alive(self, service: str = "*", instance: str = "*") -> str:
        return f"{self.root}/alive/{service}/{instance}"

    def topic_of(self, key: str) -> str:
        """The key relative to the run root (`rollouts/actor-0`), for logs and recordings."""
        return key.removeprefix(self.root + "/")
