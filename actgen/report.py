"""`actgen report`: finished runs gathered into one markdown table against the paper's numbers,
with learning curves and bar charts of the test scores (PNG and SVG, matplotlib).

Runs are grouped by what they ran (the task, the method, the preset, the split of the actions and
any setting that differs from the preset as it reads now, so that runs of an older preset or with
`--set` overrides are never averaged with the preset's own);
the seeds of a group are summarised by their mean, standard deviation and 95% t-interval, beside
each seed's own per-episode interval from its results.json. The paper's numbers are data,
`actgen/data/paper_targets.json`, with their source.
"""

from __future__ import annotations

import bisect
import hashlib
import json
import math
import os
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matplotlib import rc_context
from matplotlib.figure import Figure

from actgen.config import RunConfig, preset_changes
from actgen.errors import UserError
from actgen.fileio import atomic_write, atomic_write_bytes, ensure_writable_dir
from actgen.record.metrics_table import read_metrics
from actgen.record.reader import read_messages, recording_files
from actgen.runs import RunDir
from actgen.splits import SPLIT_NAMES

PAPER_TARGETS = Path(__file__).parent / "data" / "paper_targets.json"
T_975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
         2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)
"""The 0.975 quantile of Student's t for 1 to 30 degrees of freedom (a standard table)."""
Z_975 = 1.959964
SPLIT_COLUMNS = (("train", "train"), ("val", "validation"), ("test", "test"))
FIGURE_FORMATS = ("png", "svg")
SVG_ID_SALT = "actgen"
"""Seeds the ids of an SVG's elements (random without it) and, with no date written, makes the
same runs give the same file, so that a regenerated report's diff shows only what changed."""


def t_quantile_975(dof: int) -> float:
    """The 0.975 quantile of Student's t: from the table up to 30 degrees of freedom, beyond it
    from the Cornish-Fisher expansion around the normal quantile (within 1e-4 there)."""
    if dof < 1:
        raise ValueError("a t quantile needs at least one degree of freedom")
    if dof <= len(T_975):
        return T_975[dof - 1]
    z = Z_975
    return z + (z**3 + z) / (4 * dof) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * dof**2)


@dataclass(frozen=True)
class SeedSpread:
    """The seeds of a group on one split: their mean, standard deviation and the half-width of the
    95% t-interval of the mean (both 0 with one seed, which has no spread to measure)."""

    seeds: int
    mean: float
    sd: float
    half: float


def across_seeds(values: Sequence[float]) -> SeedSpread:
    count = len(values)
    mean = sum(values) / count
    if count < 2:
        return SeedSpread(count, mean, 0.0, 0.0)
    sd = math.sqrt(sum((value - mean) ** 2 for value in values) / (count - 1))
    return SeedSpread(count, mean, sd, t_quantile_975(count - 1) * sd / math.sqrt(count))


@dataclass(frozen=True)
class GroupKey:
    """What a group of runs ran: all that differs between its runs is the seed."""

    task: str
    """The env, with its variant where it has one: `create-push`, `recommender-mu`."""
    method: str
    preset: str
    split: str
    """The env's choice of action split (`reference`, `random`, `gran1`, ...; `-` where it has none)."""
    changes: tuple[str, ...] = ()
    """`key=value` of every setting other than the preset's (`actgen.config.preset_changes`)."""

    @property
    def slug(self) -> str:
        parts = [self.task, self.method, self.preset, self.split]
        if self.changes:
            parts.append(hashlib.sha1("\n".join(self.changes).encode()).hexdigest()[:8])
        return "-".join(parts)

    @property
    def preset_label(self) -> str:
        """The preset, with the number of settings changed from it (`local +2 settings`)."""
        if not self.changes:
            return self.preset
        return f"{self.preset} +{len(self.changes)} setting{'s' if len(self.changes) > 1 else ''}"


@dataclass(frozen=True)
class RunSummary:
    """What the report takes from one finished run directory."""

    path: Path
    key: GroupKey
    seed: int
    metric: str
    score: dict[str, float]
    low: dict[str, float]
    high: dict[str, float]
    """Bounds of each split's per-episode 95% interval."""
    env_steps: int
    run_wall_s: float | None
    embedder_reused_s: float | None
    """The seconds another run's embedder took, when this run used its embeddings (not in run_wall_s)."""
    curve: list[tuple[int, float]]
    """(env steps, validation score) of every validation during training, in order."""


def group_key(config: RunConfig) -> GroupKey:
    section = config.env_section()
    task = config.env
    if config.env == "create":
        task = f"create-{section.level}"
    elif getattr(section, "include_mu", False):
        task = f"{config.env}-mu"
    return GroupKey(task, config.method, config.preset, str(getattr(section, "split", "-")), tuple(preset_changes(config)))


def load_run(path: str | os.PathLike) -> RunSummary:
    """A finished run's summary: its config, results.json and learning curve."""
    run = RunDir(path)
    results = run.read_results()
    half = results["ci95"]
    return RunSummary(
        path=run.path, key=group_key(run.read_config()), seed=int(results["seed"]), metric=results["metric"],
        score=results["score"],
        # results.json from before the intervals' bounds were written: the symmetric interval
        low=results.get("ci95_low") or {split: results["score"][split] - half[split] for split in SPLIT_NAMES},
        high=results.get("ci95_high") or {split: results["score"][split] + half[split] for split in SPLIT_NAMES},
        env_steps=int(results["env_steps"]), run_wall_s=results.get("run_wall_s"),
        embedder_reused_s=(results.get("embeddings_from") or {}).get("wall_seconds"), curve=validation_curve(run))


def validation_curve(run: RunDir) -> list[tuple[int, float]]:
    """(env steps, validation score) of each validation the run recorded, placed at the env steps
    of the learner's metrics of that version; empty for a run that was not recorded."""
    env_steps, scores = _recorded_validations(run)
    versions = sorted(env_steps)
    return [(_steps_at(version, versions, env_steps), score) for version, score in sorted(scores.items())]


def _recorded_validations(run: RunDir) -> tuple[dict[int, int], dict[int, float]]:
    """The learner's env steps by version, and the validation score by version (the final
    evaluation's left out): from the run's metrics tables, or from its MCAP recording where it
    has none (a run made before the tables)."""
    if any(run.metrics_dir.glob("*.csv")):
        return _tabled_validations(run)
    return _mcap_validations(run)


def _tabled_validations(run: RunDir) -> tuple[dict[int, int], dict[int, float]]:
    table = read_metrics(run.metrics_dir)
    env_steps = {int(step): int(value) for series in table.series("env_steps", "learner") for step, value in zip(series.steps, series.values)}
    final_started = min((float(series.times[0]) for series in table.series("test/score", "evaluator")), default=math.inf)
    scores = {int(step): float(value) for series in table.series("val/score", "evaluator")
              for time, step, value in zip(series.times, series.steps, series.values) if time < final_started}
    return env_steps, scores


def _mcap_validations(run: RunDir) -> tuple[dict[int, int], dict[int, float]]:
    env_steps: dict[int, int] = {}
    scores: dict[int, float] = {}
    record = run.record_dir()
    if not any(record.glob("*.mcap")):
        return env_steps, scores
    for message in read_messages(recording_files([record])):
        if message.topic.startswith("metrics/learner/"):
            body = message.body()
            if "env_steps" in body["values"]:
                env_steps[body["step"]] = int(body["values"]["env_steps"])
        elif message.topic == "eval/val":
            body = message.body()
            if body["phase"] == "validation":
                scores[body["version"]] = body["score"]
    return env_steps, scores


def _steps_at(version: int, versions: list[int], env_steps: dict[int, int]) -> int:
    """The env steps of the learner's latest metrics at or before `version` (0 before any)."""
    index = bisect.bisect_right(versions, version)
    return env_steps[versions[index - 1]] if index else 0


def group_runs(runs: Iterable[RunSummary]) -> dict[GroupKey, list[RunSummary]]:
    """Runs by group, the groups in order of their keys, each group's runs by seed."""
    groups: dict[GroupKey, list[RunSummary]] = {}
    for run in runs:
        groups.setdefault(run.key, []).append(run)
    for key, members in groups.items():
        seeds = [run.seed for run in members]
        if len(set(seeds)) != len(seeds):
            raise UserError(f"two runs of {key.slug} have the same seed: {', '.join(str(run.path) for run in members)}")
    return {key: sorted(groups[key], key=lambda run: run.seed) for key in sorted(groups, key=lambda key: key.slug)}


def load_targets(path: Path = PAPER_TARGETS) -> dict[str, Any]:
    """The paper's numbers: their `source`, and by task (`tasks`) `test` and `train`, each by
    method (`mean`, a `label`)."""
    return json.loads(path.read_text())


def paper_value(targets: dict[str, Any], key: GroupKey, split: str) -> float | None:
    entry = targets["tasks"].get(key.task, {}).get(split, {}).get(key.method)
    return None if entry is None else entry["mean"]


def markdown_table(groups: dict[GroupKey, list[RunSummary]], targets: dict[str, Any]) -> str:
    """One row per run, then the mean of its group's seeds (mean ± t-interval half-width, sd)."""
    header = ["env", "method", "preset", "changes to the preset", "split", "seed", "env steps", "wall (run)", *(name for _, name in SPLIT_COLUMNS),
              "paper (test)", "paper (train)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key, runs in groups.items():
        paper = [_number(paper_value(targets, key, split)) for split in ("test", "train")]
        for run in runs:
            cells = [f"{run.score[split]:.3f} [{run.low[split]:.3f}, {run.high[split]:.3f}]" for split, _ in SPLIT_COLUMNS]
            lines.append(_row(key, str(run.seed), f"{run.env_steps:,}", _wall(run), cells, paper if len(runs) == 1 else ["", ""]))
        if len(runs) > 1:
            cells = [_spread_cell(across_seeds([run.score[split] for run in runs])) for split, _ in SPLIT_COLUMNS]
            lines.append(_row(key, f"mean of {len(runs)}", "", "", cells, paper))
    return "\n".join(lines) + "\n"


def _row(key: GroupKey, seed: str, steps: str, wall: str, cells: list[str], paper: list[str]) -> str:
    changes = "<br>".join(f"`{change}`" for change in key.changes)
    return "| " + " | ".join([key.task, key.method, key.preset, changes, key.split, seed, steps, wall, *cells, *paper]) + " |"


def _spread_cell(spread: SeedSpread) -> str:
    return f"**{spread.mean:.3f}** ± {spread.half:.3f} (sd {spread.sd:.3f})"


def _number(value: float | None) -> str:
    return "" if value is None else f"{value:g}"


def _wall(run: RunSummary) -> str:
    if run.embedder_reused_s is None:
        return _duration(run.run_wall_s)
    return f"{_duration(run.run_wall_s)} + {_duration(run.embedder_reused_s)} (embedder of another run)"


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return ""
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest} s" if minutes else f"{rest} s"


def curves_figure(key: GroupKey, runs: list[RunSummary]) -> Figure | None:
    """Validation score against env steps, one line per seed; None when no run was recorded."""
    recorded = [run for run in runs if run.curve]
    if not recorded:
        return None
    figure = Figure(figsize=(6.4, 4.0), layout="constrained")
    axes = figure.add_subplot()
    for run in recorded:
        steps, scores = zip(*run.curve)
        axes.plot(steps, scores, marker=".", label=f"seed {run.seed}")
    axes.set(xlabel="env steps", ylabel=f"validation {runs[0].metric}", title=f"{key.task}: {key.method}, {key.preset_label}, split {key.split}")
    axes.grid(alpha=0.3)
    axes.legend()
    return figure


TICK_LINE_CHARS = 22
"""The widest line of a bar's label before its method name wraps at a hyphen."""


def wrapped_method(method: str, width: int = TICK_LINE_CHARS) -> str:
    """`method` on lines of at most `width` characters, broken after its hyphens (a part longer
    than `width` keeps a line of its own)."""
    return "\n".join(textwrap.wrap(method, width, break_long_words=False))


def scores_figure(task: str, groups: dict[GroupKey, list[RunSummary]], targets: dict[str, Any]) -> Figure:
    """One bar per variant of `task`: the mean test score over seeds with its t-interval (a lone
    seed: its per-episode interval), each seed a dot, and the paper's value for the method a bar."""
    figure = Figure(figsize=(1.6 + 1.4 * len(groups), 4.0), layout="constrained")
    axes = figure.add_subplot()
    for position, (key, runs) in enumerate(groups.items()):
        scores = [run.score["test"] for run in runs]
        spread = across_seeds(scores)
        if len(runs) > 1:
            error = [[spread.half], [spread.half]]
        else:
            error = [[spread.mean - runs[0].low["test"]], [runs[0].high["test"] - spread.mean]]
        axes.bar(position, spread.mean, yerr=error, capsize=6, color="tab:blue", alpha=0.7)
        axes.scatter([position] * len(scores), scores, color="black", s=12, zorder=3)
        paper = paper_value(targets, key, "test")
        if paper is not None:
            first = not axes.get_legend_handles_labels()[0]
            axes.hlines(paper, position - 0.4, position + 0.4, colors="tab:red", linestyles="--", label="paper" if first else None)
    axes.set_xticks(range(len(groups)), [f"{wrapped_method(key.method)}\n{key.preset_label}, {key.split}" for key in groups], fontsize=8)
    axes.set(ylabel=f"test {next(iter(groups.values()))[0].metric}", title=f"{task}: test actions")
    axes.grid(axis="y", alpha=0.3)
    if axes.get_legend_handles_labels()[0]:
        axes.legend()
    return figure


@dataclass(frozen=True)
class Report:
    markdown: Path
    figures: list[Path]


def write_report(run_dirs: Iterable[str | os.PathLike], out: str | os.PathLike, targets: dict[str, Any] | None = None) -> Report:
    """Write `report.md` (the table, then the figures) and the figures, PNG and SVG, into `out`."""
    targets = load_targets() if targets is None else targets
    groups = group_runs(load_run(path) for path in run_dirs)
    if not groups:
        raise UserError("no run directories to report on")
    out = ensure_writable_dir(Path(out))
    figures: list[Path] = []
    sections = ["# Results\n\n", markdown_table(groups, targets), f"\nThe paper's numbers: {targets['source']}\n"]
    for task in sorted({key.task for key in groups}):
        of_task = {key: runs for key, runs in groups.items() if key.task == task}
        figures += _save(scores_figure(task, of_task, targets), out / f"test-{task}")
        sections.append(f"\n![{task}: test scores](test-{task}.png)\n")
    for key, runs in groups.items():
        figure = curves_figure(key, runs)
        if figure is not None:
            figures += _save(figure, out / f"curves-{key.slug}")
            sections.append(f"\n![{key.slug}: learning curves](curves-{key.slug}.png)\n")
    markdown = out / "report.md"
    atomic_write_bytes(markdown, "".join(sections).encode())
    return Report(markdown, figures)


def _save(figure: Figure, stem: Path) -> list[Path]:
    paths = [stem.with_suffix(f".{extension}") for extension in FIGURE_FORMATS]
    for path in paths:
        extension = path.suffix[1:]
        metadata = {"Date": None} if extension == "svg" else None
        with rc_context({"svg.hashsalt": SVG_ID_SALT}):
            atomic_write(path, lambda stream: figure.savefig(stream, format=extension, dpi=150, metadata=metadata))
    return paths
