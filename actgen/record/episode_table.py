"""Each actor's finished episodes as a CSV table, one row an episode: `episodes/<actor>.csv` in the
run directory, written as the actor goes.

    time,version,env,return,score,length
    1765958400.125,41,3,0.96,1.0,12

`time` is when the actor finished the rollout the episode ended in (seconds since the epoch),
`version` the weights version that played it, `env` the index of the env in the actor's vector,
`score` the environment's metric (success, click-through rate, height). These are the figures of
the actor's `episodes/<actor>` messages (`actgen.bus.schemas.EPISODE`), without the action set,
kept in a table of their own so that the metrics tables hold the metrics messages only: an actor
finishes dozens of episodes for each of its metrics messages, one a rollout (Seesaw, 16 envs x 64
steps: 54).

Reading (for a training curve per episode):

    episodes = read_episodes(run_dir.episodes_dir)  # every actor's, rows in time order
    episodes.actors, episodes.versions, episodes.scores, ...
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actgen.envs.vector import EpisodeSummary
from actgen.record.csv_table import FLUSH_SECONDS, CsvTableWriter, read_table_rows, table_files

EPISODE_COLUMNS = ("time", "version", "env", "return", "score", "length")


class EpisodeTableWriter(CsvTableWriter):
    """Appends one actor's finished episodes to its table, flushed about once a second."""

    def __init__(self, path: str | Path, flush_seconds: float = FLUSH_SECONDS):
        super().__init__(path, EPISODE_COLUMNS, flush_seconds)

    def append(self, finished_at: float, version: int, episodes: Iterable[EpisodeSummary]) -> None:
        self.append_rows((f"{finished_at:.3f}", version, episode.env_index, repr(float(episode.episode_return)),
                          repr(float(episode.score)), episode.length) for episode in episodes)


@dataclass(frozen=True)
class EpisodeTable:
    """Finished episodes of one or more actors, in time order (an actor's in the order it wrote them)."""

    actors: np.ndarray
    """The actor of each episode: its table's name (`actor-0`, ...)."""
    times: np.ndarray
    versions: np.ndarray
    envs: np.ndarray
    returns: np.ndarray
    scores: np.ndarray
    lengths: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


def read_episodes(paths: str | Path | Iterable[str | Path]) -> EpisodeTable:
    """The episode tables at `paths` (CSV files, or directories of them: a run's `episodes/`),
    together in time order. A last line cut short (an actor killed while writing) is skipped."""
    rows = [(file.stem, *row) for file in table_files(paths) for row in read_table_rows(file, EPISODE_COLUMNS, _parse_row, "an episode table")]
    rows.sort(key=lambda row: row[1])
    actors, times, versions, envs, returns, scores, lengths = zip(*rows) if rows else [()] * (len(EPISODE_COLUMNS) + 1)
    return EpisodeTable(np.array(actors, dtype=str), np.array(times, dtype=np.float64), np.array(versions, dtype=np.int64),
                        np.array(envs, dtype=np.int64), np.array(returns, dtype=np.float64), np.array(scores, dtype=np.float64),
                        np.array(lengths, dtype=np.int64))


def _parse_row(row: list[str]) -> tuple[float, int, int, float, float, int]:
    finished_at, version, env, episode_return, score, length = row
    return float(finished_at), int(version), int(env), float(episode_return), float(score), int(length)
