"""`actgen report` on two tiny fake runs: real run directories, results.json and MCAP recordings."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.cli import main
from actgen.config import load_config
from actgen.record.metrics_table import MetricsTableWriter
from actgen.record.writer import RunRecorder
from actgen.report import across_seeds, group_runs, load_run, load_targets, t_quantile_975, validation_curve, wrapped_method, write_report
from actgen.runs import RunDir

TEST_SCORES = {1: 0.70, 2: 0.76}
VALIDATIONS = {1: [(0, 0.1), (2, 0.4), (4, 0.6)], 2: [(0, 0.2), (2, 0.5), (4, 0.7)]}
"""(version, validation score) the fake evaluator published, per seed."""
STEPS_PER_VERSION = 1000


def fake_run(root: Path, seed: int, overrides: tuple[str, ...] = ()) -> RunDir:
    """A finished grid-world run of seed `seed` (the smoke preset with `overrides`): its config,
    results.json and a recording of its learner's metrics and its evaluator's validations."""
    config = load_config("gridworld", "smoke", list(overrides), seed=seed)
    run = RunDir(root / f"gridworld-s{seed}").prepare(config)
    test = TEST_SCORES[seed]
    run.write_results({
        "env": "gridworld", "method": config.method, "seed": seed, "config": "smoke", "metric": "success",
        "env_steps": 4 * STEPS_PER_VERSION, "wall_s": 30.0, "run_wall_s": 95.0, "best_version": 4,
        "score": {"train": 0.9, "val": 0.6, "test": test}, "interval": "wilson",
        "ci95": {"train": 0.02, "val": 0.03, "test": 0.03},
        "ci95_low": {"train": 0.88, "val": 0.57, "test": test - 0.029}, "ci95_high": {"train": 0.92, "val": 0.63, "test": test + 0.027},
        "episodes": {"train": 1000, "val": 1000, "test": 1000},
    })
    recorder = RunRecorder(run.record_dir(), run.run_id, config.to_json(), config.record)
    time = 1_000
    for version in range(1, 5):
        time += 1
        metrics = {"service": "learner", "instance": "0", "step": version, "time": 1.7e9 + version,
                   "values": {"env_steps": float(version * STEPS_PER_VERSION), "loss": 0.1}}
        recorder.record("metrics/learner/0", encode(schemas.METRICS, metrics), time)
    for version, score in VALIDATIONS[seed]:
        time += 1
        validation = {"split": "val", "phase": "validation", "version": version, "metric": "success", "episodes": 64,
                      "score": score, "ci95": 0.1, "episode_return": score}
        recorder.record("eval/val", encode(schemas.EVAL, validation), time)
    final = {"split": "val", "phase": "final", "version": 4, "metric": "success", "episodes": 1000, "score": 0.6, "ci95": 0.03, "episode_return": 0.6}
    recorder.record("eval/val", encode(schemas.EVAL, final), time + 1)
    recorder.close()
    return run


@pytest.fixture
def runs(tmp_path) -> list[RunDir]:
    return [fake_run(tmp_path / "runs", seed) for seed in (1, 2)]


def test_t_quantiles_match_the_standard_table():
    known = {1: 12.706, 2: 4.303, 5: 2.571, 10: 2.228, 30: 2.042, 40: 2.021, 60: 2.000, 120: 1.980}
    for dof, quantile in known.items():
        assert t_quantile_975(dof) == pytest.approx(quantile, abs=1e-3), dof
    assert t_quantile_975(10**6) == pytest.approx(1.96, abs=1e-4)


def test_across_seeds_gives_mean_sd_and_t_interval():
    spread = across_seeds([0.70, 0.76])
    assert (spread.mean, spread.sd) == pytest.approx((0.73, 0.03 * math.sqrt(2)))
    assert spread.half == pytest.approx(12.706 * 0.03 * math.sqrt(2) / math.sqrt(2))
    assert across_seeds([0.5]).half == 0.0


@pytest.mark.parametrize("method, lines", [
    ("random-utility", ["random-utility"]),
    ("ground-truth-utility-no-entropy", ["ground-truth-utility-", "no-entropy"]),
    ("hvae-xy-utility-fixed-no-entropy", ["hvae-xy-utility-fixed-", "no-entropy"]),
    ("anembeddingmethodnamedlong-nearest", ["anembeddingmethodnamedlong-", "nearest"]),
])
def test_a_bars_method_name_wraps_at_hyphens_so_that_neighbouring_labels_do_not_touch(method, lines):
    assert wrapped_method(method, width=22).split("\n") == lines


def test_learning_curve_is_validation_score_against_the_learners_env_steps(runs):
    assert validation_curve(runs[0]) == [(0, 0.1), (2 * STEPS_PER_VERSION, 0.4), (4 * STEPS_PER_VERSION, 0.6)]
    assert validation_curve(RunDir(runs[0].path.parent / "unrecorded")) == []


def test_the_learning_curve_comes_from_the_metrics_tables_where_the_run_has_them(runs):
    """The same curve as the recording's, the final evaluation's validation (after the test) left out."""
    run = runs[0]
    learner, evaluator = MetricsTableWriter(run.metrics_table("learner")), MetricsTableWriter(run.metrics_table("evaluator"))
    for version in range(1, 5):
        learner.append(1.7e9 + version, version, "learner", "0", {"env_steps": version * STEPS_PER_VERSION})
    for version, score in VALIDATIONS[1]:
        evaluator.append(1.7e9 + 10 + version, version, "evaluator", "0", {"val/score": score, "val/ci95": 0.1})
    evaluator.append(1.7e9 + 20, 4, "evaluator", "0", {"test/score": 0.7})
    evaluator.append(1.7e9 + 21, 4, "evaluator", "0", {"val/score": 0.99})
    learner.close(), evaluator.close()
    run.record_dir().rename(run.path / "recording-set-aside")
    assert validation_curve(run) == [(0, 0.1), (2 * STEPS_PER_VERSION, 0.4), (4 * STEPS_PER_VERSION, 0.6)]


def test_report_table_holds_each_seed_their_mean_and_the_papers_numbers(runs, tmp_path):
    groups = group_runs(load_run(run) for run in runs)
    assert len(groups) == 1 and [run.seed for run in next(iter(groups.values()))] == [1, 2]
    report = write_report(runs, tmp_path / "report")
    table = report.markdown.read_text()
    rows = [line for line in table.splitlines() if line.startswith("| gridworld |")]
    assert len(rows) == 3
    first, _, mean = ([cell.strip() for cell in row.strip("|").split("|")] for row in rows)
    assert first[:8] == ["gridworld", "hvae-utility", "smoke", "", "reference", "1", "4,000", "1 min 35 s"]
    assert first[8:11] == ["0.900 [0.880, 0.920]", "0.600 [0.570, 0.630]", "0.700 [0.671, 0.727]"]
    half = 12.706 * 0.03 * math.sqrt(2) / math.sqrt(2)
    assert mean[5] == "mean of 2"
    assert mean[10] == f"**0.730** ± {half:.3f} (sd {0.03 * math.sqrt(2):.3f})"
    assert mean[11:] == ["0.73", ""]  # the paper's one-hot HVAE (the smoke preset reads one-hot cells); no train score for it
    assert load_targets()["source"] in table


def test_a_run_on_another_runs_embeddings_shows_their_time_beside_its_own(runs, tmp_path):
    results = runs[1].read_results()
    runs[1].write_results({**results, "embeddings_from": {"run": str(runs[0].path), "wall_seconds": 676.4}})
    rows = [line for line in write_report(runs, tmp_path / "report").markdown.read_text().splitlines() if line.startswith("| gridworld |")]
    walls = [[cell.strip() for cell in row.strip("|").split("|")][7] for row in rows]
    assert walls == ["1 min 35 s", "1 min 35 s + 11 min 16 s (embedder of another run)", ""]


def test_a_run_with_settings_other_than_its_presets_is_a_group_of_its_own(runs, tmp_path):
    """Same method, preset and split, but more HVAE epochs: not averaged with the preset's runs,
    and the table names the setting (the seeds' numbers stay apart too)."""
    longer = fake_run(tmp_path / "longer", 1, ("embedding.epochs=8", "ppo.lr=0.0003"))
    groups = group_runs(load_run(run) for run in [*runs, longer])
    assert sorted(len(members) for members in groups.values()) == [1, 2]
    changed = next(key for key in groups if key.changes)
    assert changed.changes == ("embedding.epochs=8", "ppo.lr=0.0003") and changed.preset_label == "smoke +2 settings"
    table = write_report([*runs, longer], tmp_path / "report").markdown.read_text()
    assert "| `embedding.epochs=8`<br>`ppo.lr=0.0003` | reference | 1 |" in table


def test_report_writes_every_figure_as_png_and_svg(runs, tmp_path):
    report = write_report(runs, tmp_path / "report")
    names = sorted(path.name for path in report.figures)
    stems = ["curves-gridworld-hvae-utility-smoke-reference", "test-gridworld"]
    assert names == sorted(f"{stem}.{extension}" for stem in stems for extension in ("png", "svg"))
    markdown = report.markdown.read_text()
    for path in report.figures:
        if path.suffix == ".png":
            assert path.read_bytes().startswith(b"\x89PNG") and f"({path.name})" in markdown
        else:
            assert b"<svg" in path.read_bytes()


def test_actgen_report_command(runs, tmp_path, capsys):
    out = tmp_path / "cli-report"
    assert main(["report", *map(str, runs), "--out", str(out)]) == 0
    assert "mean of 2" in capsys.readouterr().out
    assert (out / "report.md").is_file() and (out / "test-gridworld.svg").is_file()


def test_report_refuses_two_runs_of_the_same_group_and_seed(runs, tmp_path):
    copy = fake_run(tmp_path / "again", 1)
    assert main(["report", str(runs[0]), str(copy), "--out", str(tmp_path / "out")]) == 2


def test_the_same_runs_give_the_same_figure_files_byte_for_byte(runs, tmp_path):
    first, second = write_report(runs, tmp_path / "first"), write_report(runs, tmp_path / "second")
    for one, other in zip(first.figures, second.figures, strict=True):
        assert one.name == other.name and one.read_bytes() == other.read_bytes(), one.name
