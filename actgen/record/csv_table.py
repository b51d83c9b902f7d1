"""Append-only CSV tables that a service writes as it goes (its metrics, an actor's episodes), and
reads of them that survive a service killed mid-row.

A writer opens its file on the first row (appending: a restarted service carries on its table),
writes the header to a new file, and flushes at most `flush_seconds` after a row. A table that
cannot be written (a full disk, a directory gone) is given up with one warning: the service it
belongs to carries on. Rows appended after `close` are dropped.
"""

from __future__ import annotations

import csv
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TextIO, TypeVar

from actgen.errors import UserError

FLUSH_SECONDS = 1.0
"""Rows are written to the file at most this long after they are appended."""

Row = TypeVar("Row")

log = logging.getLogger("actgen.tables")


class CsvTableWriter:
    """Appends rows of `columns` to the CSV table at `path`."""

    def __init__(self, path: str | Path, columns: Sequence[str], flush_seconds: float = FLUSH_SECONDS):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.flush_seconds = flush_seconds
        self._file: TextIO | None = None
        self._writer = None
        self._flushed_at = time.monotonic()
        self._stopped = False

    def append_rows(self, rows: Iterable[Sequence[object]]) -> None:
        if self._stopped:
            return
        try:
            self._open().writerows(rows)
            if time.monotonic() - self._flushed_at >= self.flush_seconds:
                self.flush()
        except OSError as error:
            self._give_up(error)

    def flush(self) -> None:
        if self._file is not None and not self._stopped:
            try:
                self._file.flush()
            except OSError as error:
                self._give_up(error)
        self._flushed_at = time.monotonic()

    def close(self) -> None:
        self.flush()
        self._stopped = True
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass  # already reported by the flush that failed
            self._file = None

    def _open(self):
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("a", newline="")
            self._writer = csv.writer(self._file)
            if self._file.tell() == 0:
                self._writer.writerow(self.columns)
        return self._writer

    def _give_up(self, error: OSError) -> None:
        self._stopped = True
        log.warning("no longer writing to %s: %s", self.path, error)


def read_table_rows(path: Path, columns: Sequence[str], parse: Callable[[list[str]], Row], kind: str) -> list[Row]:
    """The rows of the table at `path`, each through `parse`; a row that does not parse (the last
    one, cut short by a crash) is skipped. A file of other columns is refused as not a `kind`."""
    with path.open(newline="") as file:
        reader = csv.reader(file)
        header = next(reader, None)
        if header is not None and tuple(header) != tuple(columns):
            raise UserError(f"{path} is not {kind}: its columns are {header}, not {list(columns)}")
        rows = []
        for row in reader:
            try:
                rows.append(parse(row))
            except ValueError:
                continue
        return rows


def table_files(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """The CSV files at `paths`: files as given, directories' `*.csv` in name order."""
    given = [Path(paths)] if isinstance(paths, (str, Path)) else [Path(path) for path in paths]
    return [file for path in given for file in (sorted(path.glob("*.csv")) if path.is_dir() else [path])]
