"""Learning curves as PNG files, drawn with matplotlib from a run's metrics tables (`actgen plot`).

Each figure shows a few metrics of `actgen.record.metrics_table`, one line per metric and service
instance, against the environment steps the learner had consumed when the value was published
(read off the learner's `env_steps`; wall seconds since the run's first row where the learner
published none).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed, or wanted
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from actgen.record.metrics_table import MetricsTable, Series  # noqa: E402


@dataclass(frozen=True)
class Figure:
    """One PNG: `metrics` drawn together; `interval`, the metric of each value's 95% half-width."""

    file: str
    title: str
    metrics: tuple[str, ...]
    interval: str | None = None


FIGURES = (
    Figure("return", "Episode return (training action sets)", ("episode_return",)),
    Figure("score", "Score (training action sets)", ("score",)),
    Figure("validation", "Validation score (95% interval)", ("val/score",), interval="val/ci95"),
    Figure("losses", "Losses", ("loss", "policy_loss", "value_loss")),
    Figure("entropy", "Entropy", ("entropy",)),
    Figure("kl", "Approximate KL to the rollout policy", ("approx_kl",)),
    Figure("lag", "Policy lag (versions)", ("lag_mean", "lag_max")),
    Figure("steps_per_second", "Steps/s", ("steps_per_second",)),
)
"""The figures `plot_curves` draws: the viewer's training curves, and the validation and KL ones."""

DPI = 120


def plot_curves(table: MetricsTable, out_dir: str | Path) -> list[Path]:
    """Write one PNG per figure of `FIGURES` that has data into `out_dir`; the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    x_axis = StepAxis.of(table)
    written = []
    for figure in FIGURES:
        lines = [series for metric in figure.metrics for series in table.series(metric)]
        if not lines:
            continue
        path = out / f"{figure.file}.png"
        _draw(figure, lines, table, x_axis, path)
        written.append(path)
    return written


@dataclass(frozen=True)
class StepAxis:
    """Maps publication times to the learner's env steps (or to seconds since the first row)."""

    label: str
    times: np.ndarray
    steps: np.ndarray | None
    start: float

    @classmethod
    def of(cls, table: MetricsTable) -> StepAxis:
        learner_steps = table.series("env_steps", service="learner")
        if learner_steps:
            consumed = learner_steps[0]
            return cls("env steps (learner)", consumed.times, consumed.values, table.start)
        return cls("wall time since the first metric (s)", np.empty(0), None, table.start)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        if self.steps is None:
            return times - self.start
        return np.interp(times, self.times, self.steps, left=0.0)


def _draw(figure: Figure, lines: list[Series], table: MetricsTable, x_axis: StepAxis, path: Path) -> None:
    fig, axes = plt.subplots(figsize=(7, 4), dpi=DPI)
    try:
        several_metrics = len(figure.metrics) > 1
        for series in lines:
            label = f"{series.name} ({series.source})" if several_metrics else series.source
            x = x_axis(series.times)
            (line,) = axes.plot(x, series.values, label=label, linewidth=1.2)
            band = _interval_of(series, figure, table)
            if band is not None:
                axes.fill_between(x, series.values - band, series.values + band, color=line.get_color(), alpha=0.2, linewidth=0)
        axes.set_title(figure.title)
        axes.set_xlabel(x_axis.label)
        axes.grid(alpha=0.3)
        axes.legend(fontsize="small")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def _interval_of(series: Series, figure: Figure, table: MetricsTable) -> np.ndarray | None:
    """The half-widths published with `series`' values (the same messages), where the figure has them."""
    if figure.interval is None:
        return None
    for interval in table.series(figure.interval, service=series.service):
        if interval.instance == series.instance and np.array_equal(interval.times, series.times):
            return interval.values
    return None
