"""What a trained embedder depends on, written into its description and its training checkpoint,
and read back to decide whether an embedder on disk can be loaded or resumed."""

from __future__ import annotations

import json

from actgen.config import EMBEDDING_PROGRESS_FIELDS, HOW_RUN_FIELDS, RunConfig
from actgen.datasets import ActionDataset

LEFT_OUT = frozenset({"epochs", "clusters", *EMBEDDING_PROGRESS_FIELDS, *HOW_RUN_FIELDS})
"""Embedding settings an embedder does not depend on: its training length (so that it can be
extended), the clusters made after it, how its training is saved, and where and on how many
threads it ran (as `actgen.config.embedding_changes` leaves them out)."""
ADDED_LATER = {"decoder": "lstm"}
"""Embedding settings that joined after fingerprints were first written, with the value every
embedder trained before them had."""


def embedder_fingerprint(run: RunConfig, dataset: ActionDataset) -> str:
    """The seed, the embedding settings but LEFT_OUT, the env's settings and the dataset's manifest, as JSON."""
    settings = run.embedding.model_dump(exclude=set(LEFT_OUT))
    return json.dumps({"seed": run.seed, "embedding": settings, "env": run.env_section().model_dump(), "dataset": dataset.manifest.to_json()}, sort_keys=True)


def same_embedder(saved: str | None, current: str) -> bool:
    """Whether a saved fingerprint says what `current` says. Fingerprints written before a setting
    joined LEFT_OUT still hold it (`embedding.torch_threads`, until 2026-12-24); it is dropped
    before comparing. Those written before a setting of ADDED_LATER existed lack it; it is read
    as the value they were trained with. So their embedders load and resume as they did."""
    if saved is None:
        return False
    try:
        parsed = json.loads(saved)
    except ValueError:
        return saved == current
    if not isinstance(parsed, dict) or not isinstance(parsed.get("embedding"), dict):
        return saved == current
    settings = {**ADDED_LATER, **{name: value for name, value in parsed["embedding"].items() if name not in LEFT_OUT}}
    return json.dumps({**parsed, "embedding": settings}, sort_keys=True) == current
