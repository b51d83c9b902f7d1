"""Curves outside the viewer (issue 21 item 3): every metrics message a service's node publishes is
also appended to its CSV table in the run directory, and each actor's finished episodes to its
episode table; the tables read back in time order, a row cut short by a crash skipped; `actgen
plot` draws the learning curves from them as PNG files."""

from __future__ import annotations

import csv
import struct

import numpy as np
import pytest

from actgen.bus import schemas
from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.cli import main
from actgen.config import BusConfig
from actgen.errors import UserError
from actgen.envs.vector import EpisodeSummary
from actgen.record.episode_table import EPISODE_COLUMNS, EpisodeTableWriter, read_episodes
from actgen.record.metrics_table import COLUMNS, MetricsTableWriter, read_metrics, table_label
from actgen.record.plots import FIGURES, plot_curves
from actgen.runs import RunDir
from rl_helpers import eventually
from services.common import service_node
from services.launch.launcher import free_loopback_port

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path) -> tuple[int, int]:
    header = path.read_bytes()[:24]
    assert header[:8] == PNG_SIGNATURE, path
    return struct.unpack(">II", header[16:24])


def write_training(run: RunDir, updates: int = 5) -> None:
    """The tables of a short run: a learner, two actors and an evaluator, one message per version."""
    learner = MetricsTableWriter(run.metrics_table("learner"))
    actors = [MetricsTableWriter(run.metrics_table(f"actor-{index}")) for index in range(2)]
    evaluator = MetricsTableWriter(run.metrics_table("evaluator"))
    for version in range(1, updates + 1):
        at = 1000.0 + version
        learner.append(at, version, "learner", "0", {"env_steps": 512.0 * version, "loss": 1.0 / version, "policy_loss": -0.01,
                                                     "value_loss": 0.5 / version, "entropy": 2.0 - 0.1 * version, "approx_kl": 0.01,
                                                     "lag_mean": 0.5, "lag_max": 1.0, "steps_per_second": 900.0})
        for index, actor in enumerate(actors):
            actor.append(at - 0.5, version, "actor", f"actor-{index}", {"episode_return": 0.1 * version, "score": 0.05 * version,
                                                                       "steps_per_second": 450.0, "version": float(version - 1)})
        evaluator.append(at + 0.25, version, "evaluator", "0", {"val/score": 0.1 * version, "val/ci95": 0.02})
    for writer in (learner, *actors, evaluator):
        writer.close()


def test_tables_are_named_as_the_logs_are():
    assert [table_label(*source) for source in (("learner", "0"), ("actor", "actor-1"), ("recorder", "1"))] == ["learner", "actor-1", "recorder-1"]


def test_a_table_reads_back_in_time_order_across_files_and_restarts(tmp_path):
    run = RunDir(tmp_path)
    first = MetricsTableWriter(run.metrics_table("learner"))
    first.append(10.0, 1, "learner", "0", {"loss": 0.5, "dropped/stale": 2.0})
    first.close()
    first.append(11.5, 9, "learner", "0", {"loss": 9.0})  # from a service thread that outlived its node: dropped
    again = MetricsTableWriter(run.metrics_table("learner"))  # a restarted learner appends
    again.append(12.0, 2, "learner", "0", {"loss": 0.25})
    again.close()
    actor = MetricsTableWriter(run.metrics_table("actor-0"))
    actor.append(11.0, 7, "actor", "actor-0", {"episode_return": 0.125})
    actor.close()
    with run.metrics_table("learner").open() as file:
        rows = list(csv.reader(file))
    assert tuple(rows[0]) == COLUMNS and sum(row == list(COLUMNS) for row in rows) == 1
    table = read_metrics(run.metrics_dir)
    assert table.times.tolist() == [10.0, 10.0, 11.0, 12.0]
    assert table.names() == ["dropped/stale", "episode_return", "loss"]
    (loss,) = table.series("loss")
    assert (loss.source, loss.steps.tolist(), loss.values.tolist()) == ("learner/0", [1, 2], [0.5, 0.25])
    assert table.series("episode_return", service="learner") == []


def test_a_row_cut_short_by_a_crash_is_skipped_and_a_foreign_csv_refused(tmp_path):
    path = tmp_path / "learner.csv"
    writer = MetricsTableWriter(path)
    writer.append(1.0, 1, "learner", "0", {"loss": 0.5})
    writer.close()
    with path.open("a") as file:
        file.write("2.0,2,learner,0,lo")
    assert read_metrics(path).values.tolist() == [0.5]
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(UserError, match="is not a metrics table"):
        read_metrics(tmp_path)


def test_a_table_that_cannot_be_written_is_given_up_without_stopping_the_service(tmp_path):
    (tmp_path / "metrics").write_text("a file where the directory should be")
    writer = MetricsTableWriter(tmp_path / "metrics" / "learner.csv")
    writer.append(1.0, 1, "learner", "0", {"loss": 0.5})
    writer.append(2.0, 2, "learner", "0", {"loss": 0.25})
    writer.close()


def test_what_a_service_node_publishes_is_what_its_table_holds(tmp_path):
    run = RunDir(tmp_path / "run")
    address = f"tcp/127.0.0.1:{free_loopback_port()}"
    with open_session(BusConfig(mode="router", listen=[address])), open_session(BusConfig(connect=[address])) as session:
        watcher = Node(session, run.run_id, "test", "0")
        inbox = watcher.inbox(watcher.keys.metrics("learner", "*"), schemas.METRICS)
        learner = service_node(session, run, "learner", "0")
        received = []

        def delivered():
            learner.publish_metrics(3, {"loss": 0.75, "entropy": 1.5})
            received.extend(body for _, body in inbox.drain())
            return received

        eventually(delivered, "the learner's metrics on the bus", 20.0)
        learner.close()
        watcher.close()
    table = read_metrics(run.metrics_dir)
    published = received[0]
    rows = [(name, value) for name, value, time in zip(table.names_column, table.values, table.times) if time == published["time"]]
    assert sorted(rows) == sorted(published["values"].items())
    assert set(table.steps.tolist()) == {3} and set(table.services.tolist()) == {"learner"}


def test_plot_draws_every_learning_curve_of_a_run(tmp_path, capsys):
    run = RunDir(tmp_path / "run")
    write_training(run)
    assert main(["plot", "--run", str(run)]) == 0
    written = sorted(path.stem for path in run.plots_dir.glob("*.png"))
    assert written == sorted(figure.file for figure in FIGURES)
    assert all(png_size(path)[0] > 100 for path in run.plots_dir.glob("*.png"))
    assert "wrote 8 figure(s)" in capsys.readouterr().out


def test_plot_leaves_out_figures_without_data_and_refuses_a_directory_without_tables(tmp_path, capsys):
    run = RunDir(tmp_path / "run")
    writer = MetricsTableWriter(run.metrics_table("actor-0"))
    writer.append(5.0, 1, "actor", "actor-0", {"episode_return": 1.0})
    writer.append(6.0, 2, "actor", "actor-0", {"episode_return": 2.0})
    writer.close()
    written = plot_curves(read_metrics(run.metrics_dir), tmp_path / "figures")
    assert [path.name for path in written] == ["return.png"]
    assert main(["plot", "--run", str(tmp_path / "elsewhere")]) == 2
    assert "actgen: error: no metrics tables in" in capsys.readouterr().err


def finished(env_index: int, episode_return: float, score: float, length: int) -> EpisodeSummary:
    return EpisodeSummary(env_index, episode_return, score, length, np.arange(3))


def test_episode_tables_read_back_each_episode_exactly_in_time_order(tmp_path):
    run = RunDir(tmp_path)
    first = EpisodeTableWriter(run.episodes_table("actor-0"))
    first.append(20.0, 3, [finished(1, 0.1 + 0.2, 1.0, 12), finished(0, -0.25, 0.0, 50)])
    first.close()
    again = EpisodeTableWriter(run.episodes_table("actor-0"))  # a restarted actor appends
    again.append(30.5, 0, [finished(2, 10.01, 1.0, 7)])
    again.close()
    other = EpisodeTableWriter(run.episodes_table("actor-1"))
    other.append(25.25, 4, [finished(0, 2.0, 0.5, 9)])
    other.close()
    with run.episodes_table("actor-0").open() as file:
        assert file.readline().strip() == ",".join(EPISODE_COLUMNS)
    table = read_episodes(run.episodes_dir)
    assert len(table) == 4
    assert table.actors.tolist() == ["actor-0", "actor-0", "actor-1", "actor-0"]
    assert table.times.tolist() == [20.0, 20.0, 25.25, 30.5]
    assert table.versions.tolist() == [3, 3, 4, 0] and table.envs.tolist() == [1, 0, 0, 2]
    assert table.returns.tolist() == [0.1 + 0.2, -0.25, 2.0, 10.01]  # repr round-trips a float64 exactly
    assert table.scores.tolist() == [1.0, 0.0, 0.5, 1.0] and table.lengths.tolist() == [12, 50, 9, 7]


def test_an_episode_row_cut_short_is_skipped_and_a_metrics_table_is_not_an_episode_table(tmp_path):
    run = RunDir(tmp_path)
    writer = EpisodeTableWriter(run.episodes_table("actor-0"))
    writer.append(1.0, 1, [finished(0, 1.0, 1.0, 5)])
    writer.close()
    with run.episodes_table("actor-0").open("a") as file:
        file.write("2.000,1,1,0.")
    assert read_episodes(run.episodes_dir).lengths.tolist() == [5]
    (tmp_path / "empty").mkdir()
    assert len(read_episodes(tmp_path / "empty")) == 0
    metrics = MetricsTableWriter(run.metrics_table("actor-0"))
    metrics.append(1.0, 1, "actor", "actor-0", {"episode_return": 1.0})
    metrics.close()
    with pytest.raises(UserError, match="is not an episode table"):
        read_episodes(run.metrics_table("actor-0"))
