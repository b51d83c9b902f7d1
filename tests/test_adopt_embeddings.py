"""`--embeddings-from`: a run that takes another run's finished embeddings (issue 18's baselines
over one embedder) loads them instead of training, and is refused when the embeddings were built
with settings it does not have."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actgen.cli import main as cli_main
from actgen.config import embedding_changes, load_config
from actgen.embedding.pipeline import build_embeddings
from actgen.embedding.table import EmbeddingTable
from actgen.envs.suite import get_suite
from actgen.errors import UserError
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_TIMEOUT_SECONDS = 600


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> RunDir:
    """A gridworld smoke run whose embedder has finished (the CLI's `actgen embed`), on one thread
    where the preset says two: the embeddings do not depend on how many threads made them (and two
    would fight whatever else the machine runs)."""
    run = tmp_path_factory.mktemp("source") / "run"
    assert cli_main(["embed", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--quiet", "--set", "embedding.torch_threads=1"]) == 0
    return RunDir(run)


def prepared(path: Path, *overrides: str, seed: int | None = None) -> RunDir:
    return RunDir(path).prepare(load_config("gridworld", "smoke", list(overrides), seed=seed))


def test_only_settings_the_embeddings_depend_on_count():
    base = load_config("gridworld", "smoke")
    policy_only = load_config("gridworld", "smoke", ["ppo.entropy_coef=0", "sampling.mode=fixed", "embedding.device=cpu", "embedding.checkpoint_every=3"])
    assert embedding_changes(base, policy_only) == []
    assert embedding_changes(base, load_config("gridworld", "smoke", seed=base.seed + 1)) == [f"seed: {base.seed} -> {base.seed + 1}"]
    epochs = base.embedding.epochs
    assert embedding_changes(base, load_config("gridworld", "smoke", [f"embedding.epochs={epochs * 2}", "gridworld.encoding=moves"])) == [
        f"embedding.epochs: {epochs} -> {epochs * 2}", f"gridworld.encoding: \"{base.gridworld.encoding}\" -> \"moves\""]


def test_an_adopted_embedder_is_loaded_not_trained_again(source, tmp_path):
    run = prepared(tmp_path / "fixed", "sampling.mode=fixed", "ppo.entropy_coef=0")
    run.adopt_embeddings(source.path)
    table = build_embeddings(run.read_config(), get_suite("gridworld"), run.path, progress=False)
    np.testing.assert_array_equal(table.vectors, EmbeddingTable.load(source.embeddings).vectors)
    np.testing.assert_array_equal(np.load(run.splits)["test"], np.load(source.splits)["test"])
    # An embedder stage that trained again would have rewritten the quality report without its source.
    assert run.adopted_embeddings() == {"run": str(source.path.resolve()),
                                        "wall_seconds": json.loads(source.embedding_quality.read_text())["wall_seconds"]}
    assert not (run.embedder_dir / "checkpoint.pt").exists()
    run.adopt_embeddings(source.path)  # resuming the same run adopts nothing new


@pytest.mark.parametrize("overrides, seed, differs", [((), 7, "seed: 1 -> 7"), (("embedding.epochs=3",), None, "embedding.epochs: "),
                                                      (("gridworld.split=random",), None, "gridworld.split: ")])
def test_embeddings_built_with_other_settings_are_refused_with_the_difference(source, tmp_path, overrides, seed, differs):
    run = prepared(tmp_path / "other", *overrides, seed=seed)
    with pytest.raises(UserError, match=f"were built with other settings \\({differs}"):
        run.adopt_embeddings(source.path)
    assert not run.embeddings.exists()


def test_a_source_without_embeddings_and_given_features_are_refused(source, tmp_path):
    unfinished = prepared(tmp_path / "unfinished")
    with pytest.raises(UserError, match="has no finished embeddings"):
        prepared(tmp_path / "new").adopt_embeddings(unfinished.path)
    with pytest.raises(UserError, match="ground_truth embeddings are made afresh"):
        prepared(tmp_path / "given", "embedding.method=ground_truth").adopt_embeddings(source.path)


def test_a_run_with_its_own_embeddings_keeps_them(source, tmp_path):
    own = prepared(tmp_path / "own", "embedding.method=random")
    build_embeddings(own.read_config(), get_suite("gridworld"), own.path, progress=False)
    run = prepared(tmp_path / "own-hvae")
    run.embeddings.write_bytes(own.embeddings.read_bytes())
    with pytest.raises(UserError, match="already has its own embeddings: add --restart"):
        run.adopt_embeddings(source.path)


def test_a_launch_with_embeddings_from_reports_them_and_their_time_apart(source, tmp_path):
    run = tmp_path / "no-entropy"
    done = subprocess.run([sys.executable, "-m", "services.launch", "--preset", "smoke", "--in-process", "--no-record", "--no-view", "--quiet",
                           "--run", str(run), "--set", "ppo.entropy_coef=0", "--embeddings-from", str(source.path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=LAUNCH_TIMEOUT_SECONDS)
    assert done.returncode == 0, done.stdout + done.stderr
    results = RunDir(run).read_results()
    assert results["method"] == "hvae-utility-no-entropy"
    assert results["embeddings_from"]["run"] == str(source.path.resolve())
    assert f"embeddings from {source.path.resolve()}: their embedder's" in done.stdout
