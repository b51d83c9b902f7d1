"""The services as real processes over a real zenoh session on loopback: the smoke preset end to
end, a sync run equal to the in-process run, a late-joining actor, stale and malformed rollouts
dropped and counted while the learner carries on, a stop on the control key, and (slow) Ctrl-C.

One smoke run builds the embeddings; the other runs reuse them (the embedder loads a finished
embedder with the same settings), so that only the first pays for training the HVAE.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.config import BusConfig, RunConfig, load_config
from actgen.embedding.table import EmbeddingTable
from actgen.cli import main
from actgen.ppo.learner import load_checkpoint_state
from actgen.record.episode_table import read_episodes
from actgen.record.metrics_table import read_metrics
from actgen.record.plots import FIGURES
from actgen.record.reader import read_messages, recording_files
from actgen.runs import RunDir
from rl_helpers import Actor, eventually
from services.launch.launcher import STOPPED

ROOT = Path(__file__).resolve().parents[1]
RUN_TIMEOUT_SECONDS = 900
"""A run that has not finished by then is stuck (the smoke preset takes about a minute alone on
2 cores, several when other work shares them)."""
PATIENCE_SECONDS = 120.0
"""How long a test waits for something a live run should do (a deadline, not a timing check)."""
SPEC_KEYS = {"env", "method", "seed", "config", "metric", "env_steps", "wall_s", "run_wall_s", "best_version", "score",
             "interval", "ci95", "ci95_low", "ci95_high", "episodes"}
WALL_TIMES = ("wall_s", "run_wall_s")
SPLITS = {"train", "val", "test"}
UNOBSERVED = ("--no-record", "--no-view")
"""Runs after the first leave out the recorder and the viewer (tests/test_record*.py cover them)."""

pytestmark = pytest.mark.timeout(2 * RUN_TIMEOUT_SECONDS)


def processes_mentioning(text: str) -> list[int]:
    """Process ids whose command line contains `text` (the run directory: its services)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and entry.name != str(os.getpid()):
            try:
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def launch(run_dir: Path, *args: str) -> tuple[dict, float]:
    """Run the smoke preset with `deploy/local.sh` to its end; (results.json, wall seconds)."""
    started = time.perf_counter()
    run = LiveRun(run_dir, *args)
    try:
        code, output = run.finish()
    finally:
        run.kill()
    wall = time.perf_counter() - started
    assert code == 0, f"the run failed:\n{output}\n{logs_of(run_dir)}"
    assert "test" in output and "95% interval (wilson)" in output, output
    return RunDir(run_dir).read_results(), wall


def logs_of(run_dir: Path) -> str:
    return "\n".join(f"--- {log.name}\n{log.read_text()[-3000:]}" for log in sorted(RunDir(run_dir).logs_dir.glob("*.log")))


def embedder_outputs(run_dir: Path) -> tuple[Path, ...]:
    run = RunDir(run_dir)
    return run.datasets_dir, run.embedder_dir, run.embeddings, run.splits, run.embedding_quality


def reuse_embeddings(source: Path, target: Path) -> None:
    target.mkdir(parents=True, exist_ok=True)
    for original, copy in zip(embedder_outputs(source), embedder_outputs(target)):
        if original.is_dir():
            shutil.copytree(original, copy)
        else:
            shutil.copy2(original, copy)


def final_policy(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint_state(RunDir(run_dir).learner_checkpoint, torch.device("cpu"))["policy"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> dict[str, Any]:
    run_dir = tmp_path_factory.mktemp("smoke") / "gridworld-smoke"
    results, wall = launch(run_dir)
    print(f"\nsmoke preset end to end (distributed, 2 actors): {wall:.1f} s wall, results.json says {results['wall_s']} s")
    return {"dir": run_dir, "results": results, "wall": wall}


def test_smoke_run_writes_results_in_the_shape_of_the_spec(smoke):
    results = smoke["results"]
    config = load_config("gridworld", "smoke")
    assert set(results) == SPEC_KEYS
    assert (results["env"], results["method"], results["seed"], results["config"], results["metric"]) == (
        "gridworld", "hvae-utility", config.seed, "smoke", "success")
    for key in ("score", "ci95", "ci95_low", "ci95_high", "episodes"):
        assert set(results[key]) == SPLITS
    assert all(0.0 <= results["ci95_low"][split] <= results["score"][split] <= results["ci95_high"][split] <= 1.0 for split in SPLITS)
    assert isinstance(results["best_version"], int) and results["best_version"] >= 0
    assert isinstance(results["wall_s"], float) and results["wall_s"] > 0
    # the whole run (datasets and embedder included) outlasts its evaluator, and the launch it is part of
    assert results["wall_s"] < results["run_wall_s"] <= smoke["wall"]


def test_smoke_run_really_ran_its_episodes_and_steps(smoke):
    results, run_dir = smoke["results"], smoke["dir"]
    config = load_config("gridworld", "smoke")
    assert results["episodes"] == {split: config.evaluator.final_episodes for split in SPLITS}
    # the learner's own count, in its final checkpoint, in whole rollouts of every actor's envs
    checkpoint = load_checkpoint_state(RunDir(run_dir).learner_checkpoint, torch.device("cpu"))
    assert results["env_steps"] == checkpoint["env_steps"] >= config.ppo.total_env_steps
    assert results["env_steps"] % (config.ppo.rollout_steps * config.actor.envs_per_actor) == 0
    # at least one update, and at most one per rollout (a distributed batch takes every rollout waiting)
    assert 1 <= checkpoint["version"] <= results["env_steps"] // (config.ppo.rollout_steps * config.actor.envs_per_actor)
    # a success rate over n episodes of 0/1 outcomes has its (Wilson) interval fixed by the rate itself
    n, z = config.evaluator.final_episodes, 1.959964
    assert results["interval"] == "wilson"
    for split in SPLITS:
        p = results["score"][split]
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        assert (results["ci95_low"][split], results["ci95_high"][split]) == pytest.approx((centre - half, centre + half), abs=1e-4)
        assert results["ci95"][split] == pytest.approx(half, abs=1e-4)


def test_smoke_run_leaves_no_process_behind_and_logs_every_service(smoke):
    run_dir = smoke["dir"]
    assert processes_mentioning(str(run_dir)) == []
    assert {log.stem for log in RunDir(run_dir).logs_dir.glob("*.log")} == {"recorder", "viewer", "embedder", "learner", "actor-0", "actor-1", "evaluator"}
    assert RunDir(run_dir).best_weights.exists()


def test_smoke_run_tables_hold_every_metric_recorded_and_plot_draws_them(smoke, tmp_path):
    run = RunDir(smoke["dir"])
    tables = read_metrics(run.metrics_dir)
    assert {path.stem for path in run.metrics_dir.glob("*.csv")} == {"recorder", "viewer", "embedder", "learner", "actor-0", "actor-1", "evaluator"}
    in_tables = set(zip(tables.services.tolist(), tables.instances.tolist(), tables.names_column.tolist()))
    bodies = [message.body() for message in read_messages(recording_files([run.record_dir()])) if message.topic.startswith("metrics/")]
    recorded = {(body["service"], body["instance"], name) for body in bodies for name in body["values"]}
    assert recorded and recorded <= in_tables
    assert main(["plot", "--run", str(run), "--out", str(tmp_path)]) == 0
    assert {path.stem for path in tmp_path.glob("*.png")} == {figure.file for figure in FIGURES}


def test_smoke_run_episode_tables_hold_the_episodes_the_actors_published(smoke):
    run = RunDir(smoke["dir"])
    episodes = read_episodes(run.episodes_dir)
    assert {path.stem for path in run.episodes_dir.glob("*.csv")} == {"actor-0", "actor-1"}
    in_tables = set(zip(episodes.actors.tolist(), episodes.versions.tolist(), episodes.envs.tolist(), episodes.returns.tolist(),
                        episodes.scores.tolist(), episodes.lengths.tolist()))
    bodies = [message.body() for message in read_messages(recording_files([run.record_dir()])) if message.topic.startswith("episodes/")]
    recorded = {(body["actor"], body["version"], body["env_index"], body["episode_return"], body["score"], body["length"]) for body in bodies}
    assert recorded and recorded <= in_tables
    assert np.all((episodes.scores == 0.0) | (episodes.scores == 1.0)) and np.all(episodes.lengths >= 1)


class LiveRun:
    """`deploy/local.sh` in a process group of its own (as a terminal runs it), and a node of the
    test's own on the run's bus, connected to the launcher's router."""

    def __init__(self, run_dir: Path, *args: str):
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.output = run_dir / "launcher.out"
        with open(self.output, "wb") as output:
            self.process = subprocess.Popen(
                [str(ROOT / "deploy" / "local.sh"), "--env", "gridworld", "--preset", "smoke", "--run", str(run_dir), "--quiet", *args],
                stdout=output, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)

    @contextmanager
    def watched(self) -> Iterator[Node]:
        try:
            self.endpoint = wait_until(self._endpoint, "the launcher's router")
            with open_session(BusConfig(connect=[self.endpoint])) as session:
                node = Node(session, RunDir(self.run_dir).run_id, "test", "0")
                self.learner_metrics = node.inbox(node.keys.metrics("learner", "0"), schemas.METRICS, capacity=4096)
                self.actor_metrics = node.inbox(node.keys.metrics("actor", "*"), schemas.METRICS, capacity=4096)
                self.evals = node.inbox(node.keys.eval(), schemas.EVAL, capacity=256)
                self.learner_seen: list[dict] = []
                self.actors_seen: list[tuple[str, dict]] = []
                try:
                    yield node
                finally:
                    node.close()
        finally:
            self.kill()

    def kill(self) -> None:
        """Kill whatever is left of the launcher's process group (nothing, after a clean exit)."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait()

    def _endpoint(self) -> str | None:
        """The router's endpoint, read from the command line of a service the launcher started."""
        assert self.process.poll() is None, self.output.read_text()
        for pid in processes_mentioning(str(self.run_dir)):
            try:
                words = (Path("/proc") / str(pid) / "cmdline").read_bytes().decode().split("\0")
            except OSError:
                continue
            if "--connect" in words:
                return words[words.index("--connect") + 1]
        return None

    def poll(self) -> None:
        self.learner_seen += [body for _, body in self.learner_metrics.drain()]
        self.actors_seen += [(key.rsplit("/", 1)[-1], body) for key, body in self.actor_metrics.drain()]

    def learner_value(self, name: str, default: float = 0.0) -> float:
        """The learner's latest published value of metric `name`."""
        self.poll()
        return self.learner_seen[-1]["values"].get(name, default) if self.learner_seen else default

    def learner_version(self) -> int:
        self.poll()
        return self.learner_seen[-1]["step"] if self.learner_seen else -1

    def versions_of(self, actor: str) -> list[float]:
        """The weights versions `actor` reported, rollout by rollout."""
        self.poll()
        return [body["values"]["version"] for name, body in self.actors_seen if name == actor]

    def finish(self) -> tuple[int, str]:
        """(exit status, output) of the launcher."""
        code = self.process.wait(timeout=RUN_TIMEOUT_SECONDS)
        return code, self.output.read_text()


def wait_until(probe: Callable[[], Any], what: str) -> Any:
    return eventually(probe, what, PATIENCE_SECONDS)


@pytest.fixture(scope="module")
def sync_run(smoke, tmp_path_factory) -> dict[str, Any]:
    """The smoke preset in sync mode with two actor processes, watched on the bus."""
    run_dir = tmp_path_factory.mktemp("sync") / "gridworld-sync"
    reuse_embeddings(smoke["dir"], run_dir)
    live = LiveRun(run_dir, "--sync", *UNOBSERVED)
    with live.watched():
        code, output = live.finish()
        live.poll()
        finals = [body for _, body in live.evals.drain() if body["phase"] == "final"]
    assert code == 0, output + logs_of(run_dir)
    return {"dir": run_dir, "results": RunDir(run_dir).read_results(), "learner": live.learner_seen, "finals": finals}


@pytest.fixture(scope="module")
def in_process_run(smoke, tmp_path_factory) -> dict[str, Any]:
    run_dir = tmp_path_factory.mktemp("in-process") / "gridworld-in-process"
    reuse_embeddings(smoke["dir"], run_dir)
    results, _ = launch(run_dir, "--in-process", *UNOBSERVED)
    return {"dir": run_dir, "results": results}


def test_sync_run_has_no_policy_lag_and_uses_every_actor(sync_run):
    updates = sync_run["learner"]
    assert len(updates) >= 2
    assert all(body["values"]["lag_max"] == 0.0 and body["values"]["rollouts"] == 2.0 for body in updates)
    assert not any(name.startswith(("dropped/", "rejected/")) for body in updates for name in body["values"])


def test_sync_run_gives_the_same_results_and_weights_as_the_in_process_run(sync_run, in_process_run):
    sync, in_process = dict(sync_run["results"]), dict(in_process_run["results"])
    for key in WALL_TIMES:
        sync.pop(key), in_process.pop(key)
    assert sync == in_process
    first, second = final_policy(sync_run["dir"]), final_policy(in_process_run["dir"])
    assert first.keys() == second.keys()
    for name in first:
        assert torch.equal(first[name], second[name]), name


def test_actgen_eval_reproduces_the_final_test_evaluation(sync_run):
    results = sync_run["results"]
    final_test = [body for body in sync_run["finals"] if body["split"] == "test"]
    assert len(final_test) == 1 and final_test[0]["episodes"] == results["episodes"]["test"]
    done = subprocess.run([sys.executable, "-m", "actgen.cli", "eval", "--run", str(sync_run["dir"]), "--split", "test"],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_SECONDS, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    match = re.search(r"version (\d+)\): ([\d.]+) ± ([\d.]+) over (\d+) episodes \(mean return (-?[\d.]+)\)", done.stdout)
    assert match, done.stdout
    version, score, ci95, episodes, episode_return = match.groups()
    assert int(version) == results["best_version"] and int(episodes) == results["episodes"]["test"]
    assert float(score) == pytest.approx(results["score"]["test"], abs=1e-4)
    assert float(ci95) == pytest.approx(results["ci95"]["test"], abs=1e-4)
    assert float(episode_return) == pytest.approx(final_test[0]["episode_return"], abs=1e-4)


LIVE_OVERRIDES = ("ppo.total_env_steps=100000000", "learner.checkpoint_every=1", "evaluator.every_versions=1000000")
"""A run that trains until it is stopped, checkpointing every version and validating only version 0."""


@pytest.fixture(scope="module")
def live_run(smoke, tmp_path_factory) -> dict[str, Any]:
    """A distributed run with one actor: after training has begun, a second actor joins, and
    stale, future, malformed and out-of-range rollouts are sent to the learner; then a stop on
    the control key (as another command would send) ends the run."""
    run_dir = tmp_path_factory.mktemp("live") / "gridworld-live"
    reuse_embeddings(smoke["dir"], run_dir)
    run = load_config("gridworld", "smoke", ["actor.actors=1", *LIVE_OVERRIDES])
    live = LiveRun(run_dir, "--actors", "1", *UNOBSERVED, *(f"--set={override}" for override in LIVE_OVERRIDES))
    seen: dict[str, Any] = {}
    with live.watched() as node:
        wait_until(lambda: live.learner_version() > run.learner.max_policy_lag, "training")
        seen["joined_at"] = live.learner_version()
        late_log = RunDir(run_dir).log("actor-late")
        with open(late_log, "wb") as log:
            late = subprocess.Popen([sys.executable, "-m", "services.actor", "--run", str(run_dir), "--instance", "actor-late",
                                     "--connect", live.endpoint], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        try:
            seen["versions_before_bad_rollouts"] = live.learner_version()
            send_bad_rollouts(node, run, run_dir, current=live.learner_version())
            for name in ("rejected/malformed", "rejected/future_version", "rejected/unknown_action", "rejected/untrained_action", "dropped/stale"):
                wait_until(lambda name=name: live.learner_value(name) >= 1, name)
            seen["learner_after_bad_rollouts"] = dict(live.learner_seen[-1]["values"])
            wait_until(lambda: live.learner_version() >= seen["versions_before_bad_rollouts"] + 3, "updates after the bad rollouts")
            wait_until(lambda: live.versions_of("actor-late"), "the late actor's metrics")
            wait_until(lambda: "actor-late" in streams_used(run_dir), "the late actor's rollouts in an update")
            seen["live_actors"] = wait_until(lambda: live.learner_value("live_actors") == 2 and 2, "two live actors")
            seen["late_versions"] = live.versions_of("actor-late")
            stop = encode(schemas.CONTROL, {"command": "stop", "reason": "test"})
            control = node.publisher(node.keys.control)
            wait_until(lambda: control.put(stop) or live.process.poll() is not None, "the launcher's exit")
            seen["late_exit"] = late.wait(timeout=60)
        finally:
            if late.poll() is None:
                late.kill()
                late.wait()
            seen["late_output"] = late_log.read_text()
        seen["launcher_exit"], seen["launcher_output"] = live.finish()
    seen["processes_left"] = processes_mentioning(str(run_dir))
    seen["checkpoint"] = load_checkpoint_state(RunDir(run_dir).learner_checkpoint, torch.device("cpu"))
    return seen


def streams_used(run_dir: Path) -> set[str]:
    """The actors whose rollouts went into an update, from the learner's checkpoint (its reward
    scaler keeps a running return per actor it has trained on)."""
    checkpoint = RunDir(run_dir).learner_checkpoint
    if not checkpoint.exists():
        return set()
    return {stream for stream, _, _ in load_checkpoint_state(checkpoint, torch.device("cpu"))["reward_scaler"]["streams"]}


def send_bad_rollouts(node: Node, run: RunConfig, run_dir: Path, current: int) -> None:
    """Real rollouts of the run's envs and embeddings that the learner must not train on: one stale
    (version 0), one from the future, one choosing one past its set (grid-world sets have no stop),
    one whose set holds a test action, and a payload that is not a message."""
    table = EmbeddingTable.load(RunDir(run_dir).embeddings)
    actor = Actor(run, table, "intruder")
    publisher = node.publisher(node.keys.rollouts("intruder"), reliable=True)
    wait_until(lambda: publisher.matching_status.matching, "the learner's subscription")
    learner_start = node.wait_for(lambda: node.fetch_latest(node.keys.weights, schemas.WEIGHTS), "weights")["incarnation"]
    rollout, _ = actor.collect(version=0, incarnation=learner_start)
    body = rollout.to_body()
    past_the_set = body["choice"].copy()
    past_the_set[0, 0] = body["set_table"].shape[1]
    with_a_test_action = body["set_table"].copy()
    with_a_test_action[0, 0] = table.splits.test[0]
    for bad in ({"version": 0}, {"version": current + 1000}, {"version": current, "choice": past_the_set},
                {"version": current, "set_table": with_a_test_action}):
        publisher.put(encode(schemas.ROLLOUT, {**body, **bad}))
    publisher.put(b"\x92 not a rollout")


def test_a_late_joining_actor_gets_embeddings_and_weights_and_its_rollouts_are_used(live_run):
    assert live_run["late_versions"], live_run["late_output"]
    # it started from the latest weights (served by the learner's queryable), not from version 0
    assert min(live_run["late_versions"]) >= live_run["joined_at"]
    assert live_run["live_actors"] == 2
    assert {"actor-0", "actor-late"} <= {stream for stream, _, _ in live_run["checkpoint"]["reward_scaler"]["streams"]}


def test_stale_rollouts_are_dropped_and_counted(live_run):
    assert live_run["learner_after_bad_rollouts"]["dropped/stale"] >= 1
    assert live_run["checkpoint"]["dropped"]["stale"] >= 1
    assert "intruder" not in {stream for stream, _, _ in live_run["checkpoint"]["reward_scaler"]["streams"]}


def test_bad_rollouts_are_rejected_by_reason_and_the_learner_carries_on(live_run):
    values = live_run["learner_after_bad_rollouts"]
    assert values["rejected/malformed"] >= 1 and values["rejected/future_version"] >= 1 and values["rejected/unknown_action"] >= 1
    assert values["rejected/untrained_action"] >= 1
    assert live_run["checkpoint"]["version"] >= live_run["versions_before_bad_rollouts"] + 3


def test_a_stop_on_the_control_key_ends_every_service(live_run):
    """The launcher ends with one line, having waited for its services; the actor that joined
    late, which only the stop could end, exits cleanly."""
    assert live_run["launcher_exit"] == 2 and f"actgen: error: {STOPPED}" in live_run["launcher_output"]
    assert live_run["late_exit"] == 0, live_run["late_output"]
    assert live_run["processes_left"] == []


@pytest.mark.slow
def test_ctrl_c_stops_every_service_and_keeps_the_checkpoint(smoke, tmp_path):
    run_dir = tmp_path / "gridworld-interrupted"
    reuse_embeddings(smoke["dir"], run_dir)
    live = LiveRun(run_dir, *UNOBSERVED, f"--set={LIVE_OVERRIDES[0]}", f"--set={LIVE_OVERRIDES[1]}")
    with live.watched():
        wait_until(lambda: live.learner_version() >= 1, "training")
        os.killpg(live.process.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
        code, output = live.finish()
    assert code == 130 and "interrupted; every service was stopped" in output, output
    assert processes_mentioning(str(run_dir)) == []
    assert load_checkpoint_state(RunDir(run_dir).learner_checkpoint, torch.device("cpu"))["version"] >= 1


@pytest.mark.slow
def test_sync_and_in_process_runs_built_from_scratch_are_the_same(tmp_path):
    """As above, with each run building its own datasets and embedder (one torch thread each)."""
    threads = "--set=embedding.torch_threads=1"
    sync, _ = launch(tmp_path / "sync", "--sync", threads, *UNOBSERVED)
    in_process, _ = launch(tmp_path / "in-process", "--in-process", threads, *UNOBSERVED)
    for key in WALL_TIMES:
        sync.pop(key), in_process.pop(key)
    assert sync == in_process
    first, second = final_policy(tmp_path / "sync"), final_policy(tmp_path / "in-process")
    assert all(torch.equal(first[name], second[name]) for name in first)
    np.testing.assert_array_equal(np.load(RunDir(tmp_path / "sync").embeddings)["vectors"], np.load(RunDir(tmp_path / "in-process").embeddings)["vectors"])
