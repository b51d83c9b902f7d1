"""The run directory (issue 15): `RunDir` names every file of a run, under the directory and each
its own, the same files as the README's table; what it writes comes back as written, whole."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config, setting_changes
from actgen.errors import UserError
from actgen.ppo.learner import run_policy_weights
from actgen.runs import MAX_CHANGES_SHOWN, RunDir

ROOT = Path(__file__).resolve().parents[1]
NAMED = {"datasets": "<env>", "log": "<service>", "metrics_table": "<service>", "episodes_table": "<actor>"}
"""The RunDir methods that take a name, and the placeholder the README writes for it."""


def named_paths(run: RunDir) -> dict[str, Path]:
    """Every path RunDir names: its path properties, the record directory, and one of each named path."""
    paths = {name: getattr(run, name) for name, member in vars(RunDir).items() if isinstance(member, property) and name != "run_id"}
    paths |= {f"{method}({placeholder})": getattr(run, method)(placeholder) for method, placeholder in NAMED.items()}
    return paths | {"record_dir()": run.record_dir()}


def readme_table_files() -> set[str]:
    """The files of the README's "What a run writes" table, as written in its first column."""
    section = (ROOT / "README.md").read_text().split("## What a run writes", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    return {name.rstrip("/") for row in rows for name in re.findall(r"`([^`]+)`", row.split("|")[1])}


def test_every_path_is_inside_the_run_directory_and_its_own(tmp_path):
    run = RunDir(tmp_path / "run")
    paths = named_paths(run)
    assert all(path.is_relative_to(run.path) and path != run.path for path in paths.values()), paths
    assert len(set(paths.values())) == len(paths), paths
    assert run.record_dir("1") == run.record_dir() / "1"


def test_the_readme_table_lists_the_files_of_run_dir(tmp_path):
    run = RunDir(tmp_path)
    paths = set(named_paths(run).values())
    leaves = {path for path in paths if not any(other.is_relative_to(path) for other in paths - {path})}
    assert {str(path.relative_to(run.path)) for path in leaves} == readme_table_files()


def test_a_run_directory_is_a_path_like_with_its_run_id(tmp_path):
    run = RunDir(tmp_path / "gridworld smoke")
    assert os.fspath(run) == str(run) == str(tmp_path / "gridworld smoke")
    assert Path(run) == run.path and RunDir(run).path == run.path
    assert run.run_id == "gridworld_smoke"


def test_prepare_creates_the_directory_and_saves_the_config_it_reads_back(tmp_path):
    config = load_config("gridworld", "smoke", ["ppo.lr=3e-4"], seed=7)
    run = RunDir(tmp_path / "new" / "run").prepare(config)
    assert run.config.is_file() and run.read_config() == config


def test_best_weights_come_back_with_their_version_and_score(tmp_path):
    run = RunDir(tmp_path)
    tensors = {"layer.weight": np.arange(6, dtype=np.float32).reshape(2, 3), "layer.bias": np.array([0.5, -1.0], np.float32)}
    assert run.saved_best() is None
    run.save_best_weights(12, tensors, 0.625)
    version, loaded = run.load_best_weights()
    assert version == 12 and loaded.keys() == tensors.keys()
    for name, tensor in tensors.items():
        np.testing.assert_array_equal(loaded[name], tensor)
    score, best_version, best = run.saved_best()
    assert (score, best_version, best.keys()) == (0.625, 12, tensors.keys())


def test_missing_or_damaged_policy_weights_are_one_clear_user_error(tmp_path):
    run = RunDir(tmp_path)
    with pytest.raises(UserError, match=f"no best weights at {re.escape(str(run.best_weights))}: has the run validated"):
        run.load_best_weights()
    with pytest.raises(UserError, match=f"no checkpoint at {re.escape(str(run.learner_checkpoint))}"):
        run_policy_weights(run, "latest")
    run.best_weights.parent.mkdir()
    run.best_weights.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{broken")
    with pytest.raises(UserError, match=f"corrupt weights file {re.escape(str(run.best_weights))}"):
        run_policy_weights(run, "best")
    with pytest.raises(UserError, match="corrupt weights file"):
        run.saved_best()


RESULTS = {"env": "gridworld", "method": "hvae-utility", "seed": 1, "score": {"train": 0.9, "val": 0.75, "test": 0.7375}}


def test_results_round_trip(tmp_path):
    run = RunDir(tmp_path)
    run.write_results(RESULTS)
    assert run.read_results() == RESULTS


def test_results_are_written_to_a_temporary_name_then_renamed_over_the_old_file(tmp_path, monkeypatch):
    """At the moment of the rename the old results are still whole under their name, and the new
    ones whole under another name beside them: a reader sees one or the other, never a part."""
    run = RunDir(tmp_path)
    run.write_results({"old": True})
    renames = []
    rename = os.replace

    def watched_rename(source, target) -> None:
        renames.append((Path(source), Path(target), run.read_results(), Path(source).read_text()))
        rename(source, target)

    monkeypatch.setattr(os, "replace", watched_rename)
    run.write_results(RESULTS)
    [(source, target, visible, written)] = renames
    assert target == run.results and source.parent == run.path and source != target
    assert visible == {"old": True} and written == run.results.read_text()
    assert run.read_results() == RESULTS and sorted(tmp_path.iterdir()) == [run.results]


def test_missing_or_damaged_results_are_one_clear_user_error(tmp_path):
    run = RunDir(tmp_path)
    with pytest.raises(UserError, match="no results at"):
        run.read_results()
    run.results.write_text('{"env": "gridw')
    with pytest.raises(UserError, match=f"cannot read {re.escape(str(run.results))}"):
        run.read_results()


def test_the_launcher_address_is_read_back_while_its_process_lives_and_gone_once_removed(tmp_path):
    run = RunDir(tmp_path / "my run")
    run.path.mkdir()
    run.write_launcher_address("tcp/127.0.0.1:7447")
    assert run.read_launcher_address() == ("tcp/127.0.0.1:7447", "my_run")
    run.remove_launcher_address()
    assert not run.launcher.exists()
    with pytest.raises(UserError, match="no launcher is running"):
        run.read_launcher_address()


def test_the_same_settings_resume_and_other_settings_are_refused_with_what_differs(tmp_path):
    run = RunDir(tmp_path / "run").prepare(load_config("gridworld", "smoke"))
    saved = run.config.read_bytes()
    run.prepare(load_config("gridworld", "smoke"))  # the same command again: a resume
    local = load_config("gridworld", "local")
    with pytest.raises(UserError) as refusal:
        run.prepare(local)
    message = str(refusal.value)
    assert "holds a run with other settings" in message and "--restart" in message and "\n" not in message
    hidden = len(setting_changes(load_config("gridworld", "smoke"), local)) - MAX_CHANGES_SHOWN
    assert 'preset: "smoke" -> "local"' in message and f"embedding.epochs: 4 -> {local.embedding.epochs}" in message
    assert hidden > 0 and message.count(" -> ") == MAX_CHANGES_SHOWN and f"; and {hidden} more)" in message
    assert run.config.read_bytes() == saved


def test_how_a_run_is_carried_out_may_change_on_a_resume(tmp_path):
    run = RunDir(tmp_path / "run").prepare(load_config("gridworld", "smoke"))
    changed = load_config("gridworld", "smoke", ["record.rerun_url='rerun+http://127.0.0.1:9/proxy'", "supervision.max_restarts=1",
                                                  "ppo.device='cpu'", "learner.torch_threads=2", "embedding.torch_threads=1", "actor.torch_threads=2"])
    assert run.prepare(changed).read_config() == changed


def test_restart_removes_the_runs_outputs_only_and_saves_the_new_config(tmp_path):
    run = RunDir(tmp_path / "run").prepare(load_config("gridworld", "smoke"))
    run.write_results({"score": 1.0})
    run.datasets("gridworld").mkdir(parents=True)
    (run.datasets("gridworld") / "manifest.json").write_text("{}")
    mine = run.path / "notes.txt"
    mine.write_text("kept")
    local = load_config("gridworld", "local")
    run.prepare(local, restart=True)
    assert run.read_config() == local and not run.results.exists() and not run.datasets_dir.exists()
    assert mine.read_text() == "kept"


def test_a_damaged_saved_config_is_refused_with_how_to_start_over(tmp_path):
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    run.config.write_text("{ truncated")
    with pytest.raises(UserError, match="cannot read config .*add --restart to start the run in .* over"):
        run.prepare(load_config("gridworld", "smoke"))
    assert run.prepare(load_config("gridworld", "smoke"), restart=True).read_config() == load_config("gridworld", "smoke")


def test_files_are_written_readable_by_others_as_the_umask_allows(tmp_path):
    run = RunDir(tmp_path / "run").prepare(load_config("gridworld", "smoke"))
    run.write_results({"score": 1.0})
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(run.config.stat().st_mode) == stat.S_IMODE(run.results.stat().st_mode) == 0o666 & ~umask


def test_new_results_have_a_new_stamp(tmp_path):
    run = RunDir(tmp_path)
    assert run.results_stamp() is None
    run.write_results({"score": 0.5})
    first = run.results_stamp()
    run.write_results({"score": 0.5})
    assert first is not None and run.results_stamp() not in (None, first)
