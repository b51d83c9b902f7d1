"""`--embeddings-from`: a run that takes another run's finished embeddings (issue 18's baselines
over one embedder) loads them instead of training, and is refused when the embeddings were built
with settings it does not have."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actgen.cli import main as cli_main
from actgen.config import embedding_changes, load_config
from actgen.embedding.fingerprint import same_embedder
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


def source_with_fingerprint(source: RunDir, path: Path, without: tuple[str, ...] = (), **embedding_settings) -> RunDir:
    """A copy of `source` whose embedder description says it was trained with `embedding_settings`
    (as well as, or instead of, its own), and says nothing of the settings named in `without`."""
    shutil.copytree(source.path, path, symlinks=True)
    copy = RunDir(path)
    description = json.loads(copy.embedder_description.read_text())
    fingerprint = json.loads(description["fingerprint"])
    fingerprint["embedding"].update(embedding_settings)
    for name in without:
        del fingerprint["embedding"][name]
    description["fingerprint"] = json.dumps(fingerprint, sort_keys=True)
    copy.embedder_description.write_text(json.dumps(description))
    return copy


@pytest.mark.parametrize("without, settings", [((), {"torch_threads": 2}), (("decoder",), {})])
def test_an_embedder_with_an_older_fingerprint_is_loaded_not_trained_again(source, tmp_path, without, settings):
    """Embedders saved before 2026-12-24 wrote `embedding.torch_threads` into their fingerprint;
    those saved before `embedding.decoder` existed (2026-12-24) say nothing of it."""
    older = source_with_fingerprint(source, tmp_path / "older", without, **settings)
    run = prepared(tmp_path / "adopting")
    run.adopt_embeddings(older.path)
    table = build_embeddings(run.read_config(), get_suite("gridworld"), run.path, progress=False)
    np.testing.assert_array_equal(table.vectors, EmbeddingTable.load(source.embeddings).vectors)
    assert run.adopted_embeddings()["run"] == str(older.path.resolve())


def test_an_adopted_embedder_trained_otherwise_is_refused_not_trained_again(source, tmp_path):
    instance_dim = load_config("gridworld", "smoke").embedding.instance_dim
    other = source_with_fingerprint(source, tmp_path / "other", instance_dim=instance_dim + 1)
    run = prepared(tmp_path / "adopting")
    run.adopt_embeddings(other.path)
    with pytest.raises(UserError, match="the embedder adopted from .* was trained with other settings"):
        build_embeddings(run.read_config(), get_suite("gridworld"), run.path, progress=False)
    assert not run.embedder_checkpoint.exists()


def test_fingerprints_agree_on_what_the_embedder_learned_from():
    current = json.dumps({"seed": 1, "embedding": {"action_dim": 8, "decoder": "lstm"}, "env": {}}, sort_keys=True)
    assert same_embedder(json.dumps({"seed": 1, "embedding": {"action_dim": 8, "torch_threads": 2, "device": "cpu"}, "env": {}}), current)
    assert not same_embedder(json.dumps({"seed": 1, "embedding": {"action_dim": 8}, "env": {}}), current.replace("lstm", "mlp"))
    assert not same_embedder(json.dumps({"seed": 1, "embedding": {"action_dim": 9}, "env": {}}), current)
    assert not same_embedder(json.dumps({"seed": 2, "embedding": {"action_dim": 8}, "env": {}}), current)
    assert not same_embedder(None, current)
    assert same_embedder("benchmark", "benchmark") and not same_embedder("benchmark", current)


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
