"""A run's metrics as plain CSV tables, written as the run goes and read back for plots and reports.

Every service instance appends the metrics it publishes to a table of its own in the run directory,
`metrics/<label>.csv` (`learner.csv`, `actor-0.csv`, `evaluator.csv`, ...: `table_label`), so the
curves survive a run without the recorder or the viewer, on every host a service runs on. The
format is long, one row per metric value, and so new metric names need no new columns:

    time,step,service,instance,name,value
    1765958400.125,3,learner,0,policy_loss,-0.0123

`time` is when the service published (seconds since the epoch), `step` the step it published with
(the weights version for the learner and the evaluator, the rollout count for an actor) and `name`
the metric's name as the viewer's `/curves/<name>/...` shows it. A run resumed in the same
directory appends to the same tables.

Reading (for `actgen plot` and reports):

    table = read_metrics(run_dir.metrics_dir)       # every table of the run, rows in time order
    table.names()                                   # the metric names present
    for series in table.series("policy_loss"):      # one series per service instance
        series.source, series.times, series.steps, series.values
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actgen.record.csv_table import FLUSH_SECONDS, CsvTableWriter, read_table_rows, table_files

COLUMNS = ("time", "step", "service", "instance", "name", "value")


def table_label(service: str, instance: str) -> str:
    """The name of a service instance's table, as its log is named: `learner` for instance 0,
    `actor-0` for an actor named so, `recorder-1` for a second recorder."""
    if instance == "0":
        return service
    return instance if instance.startswith(f"{service}-") else f"{service}-{instance}"


class MetricsTableWriter(CsvTableWriter):
    """Appends one service instance's metrics to its CSV table, flushed about once a second
    (`actgen.record.csv_table.CsvTableWriter`)."""

    def __init__(self, path: str | Path, flush_seconds: float = FLUSH_SECONDS):
        super().__init__(path, COLUMNS, flush_seconds)

    def append(self, published_at: float, step: int, service: str, instance: str, values: Mapping[str, float]) -> None:
        """One row per value of a metrics message."""
        self.append_rows((repr(published_at), step, service, instance, name, repr(float(value))) for name, value in values.items())


@dataclass(frozen=True)
class Series:
    """One metric of one service instance, in time order."""

    name: str
    service: str
    instance: str
    times: np.ndarray
    """Seconds since the epoch, float64."""
    steps: np.ndarray
    """The step each value was published with, int64."""
    values: np.ndarray
    """float64."""

    @property
    def source(self) -> str:
        """`service/instance`, as the viewer names a series."""
        return f"{self.service}/{self.instance}"


@dataclass(frozen=True)
class MetricsTable:
    """The rows of a run's metrics tables, in time order."""

    times: np.ndarray
    steps: np.ndarray
    services: np.ndarray
    instances: np.ndarray
    names_column: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.times)

    @property
    def start(self) -> float:
        """The time of the first row (NaN for an empty table)."""
        return float(self.times[0]) if len(self) else math.nan

    def names(self) -> list[str]:
        """The metric names present, sorted."""
        return sorted(set(self.names_column.tolist()))

    def series(self, name: str, service: str | None = None) -> list[Series]:
        """Every series of metric `name` (of `service` only, if given), one per service instance."""
        chosen = self.names_column == name
        if service is not None:
            chosen &= self.services == service
        sources = sorted(set(zip(self.services[chosen].tolist(), self.instances[chosen].tolist())))
        found = []
        for source_service, source_instance in sources:
            rows = chosen & (self.services == source_service) & (self.instances == source_instance)
            found.append(Series(name, source_service, source_instance, self.times[rows], self.steps[rows], self.values[rows]))
        return found


def read_metrics(paths: str | Path | Iterable[str | Path]) -> MetricsTable:
    """The metrics tables at `paths` (CSV files, or directories of them: a run's `metrics/`),
    together in time order. A last line cut short (a service killed while writing) is skipped."""
    rows = [row for path in table_files(paths) for row in read_table_rows(path, COLUMNS, _parse_row, "a metrics table")]
    rows.sort(key=lambda row: row[0])
    columns = list(zip(*rows)) if rows else [()] * len(COLUMNS)
    times, steps, services, instances, names, values = columns
    return MetricsTable(np.array(times, dtype=np.float64), np.array(steps, dtype=np.int64), np.array(services, dtype=str),
                        np.array(instances, dtype=str), np.array(names, dtype=str), np.array(values, dtype=np.float64))


def _parse_row(row: list[str]) -> tuple[float, int, str, str, str, float]:
    published_at, step, service, instance, name, value = row
    return float(published_at), int(step), service, instance, name, float(value)
