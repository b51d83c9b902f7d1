"""Actor-learner throughput over zenoh: the environment steps per second the learner consumes in
distributed mode (1 and 2 actor processes), in sync mode (2 actor processes, no policy lag) and in
the in-process mode (every service a thread of one process), with the learner's update time per
1,000 steps and the latency of the weights broadcast.

    python benchmarks/throughput.py               # every mode
    python benchmarks/throughput.py --updates 40  # longer runs, steadier figures
    python benchmarks/throughput.py --set actor.rollouts_ahead=2   # any setting, in every mode

Each mode is a real run of the grid world started by the launcher, with the `local` preset's
rollout and batch sizes and ground-truth embeddings (so that no embedder is trained), without the
recorder and the viewer (benchmarks/recording.py measures those). An observer
process on the run's bus records the metrics the learner and the actors publish and when each
weights version reaches it. The learner's rate is measured from its published env_steps between
its WARMUP_UPDATES-th update and its last, so that start-up is left out. Figures are printed,
never asserted; the CPU time of other processes on the machine during each run is printed too,
and the actors' idle fraction (the part of their time since their first weights not spent
collecting: waiting for weights, mostly while the learner updates).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from actgen.bus import schemas
from actgen.bus.node import POLL_SECONDS, Node
from actgen.bus.session import open_session
from actgen.config import BusConfig, load_config
from actgen.runs import RunDir
from services.launch.launcher import Launcher

WARMUP_UPDATES = 2
"""Learner updates left out of the rate: actors start, fetch embeddings and weights meanwhile."""
BENCHMARK_SETTINGS = [
    "embedding.method=ground_truth",
    "evaluator.every_versions=1000000000",  # version 0 only: validation would compete for the cores
    "evaluator.val_episodes=32",
    "evaluator.final_episodes=32",
]
BUSY_FIELDS = slice(0, 8)
"""user, nice, system, idle, iowait, irq, softirq, steal in /proc/stat's cpu line."""
IDLE_FIELDS = (3, 4)


@dataclass(frozen=True)
class Mode:
    label: str
    actors: int
    sync: bool = False
    in_process: bool = False


MODES = (
    Mode("distributed, 1 actor", 1),
    Mode("distributed, 2 actors", 2),
    Mode("sync, 2 actors", 2, sync=True),
    Mode("in-process, 2 actors", 2, sync=True, in_process=True),
)


@dataclass(frozen=True)
class Figures:
    steps_per_second: float
    update_seconds_per_1000_steps: float
    delivery_ms: float
    """Median time from the learner's publish to a weights message reaching the observer."""
    pickup_ms: float
    """Median time from the learner's publish to an actor adopting the weights (between rollouts)."""
    lag_mean: float
    dropped: float
    actors_idle: float
    """The actors' mean idle fraction at their last rollout (nan where the actors do not report it)."""
    updates: int
    wall_seconds: float
    other_cores: float
    """Cores' worth of CPU time that processes outside this benchmark used during the run."""


def observe(endpoint: str, run_id: str, output: Path) -> None:
    """Record the run's learner and actor metrics, and each weights version's delivery delay, as
    JSON lines, until SIGTERM."""
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    with open_session(BusConfig(connect=[endpoint])) as session, open(output, "w") as lines:
        node = Node(session, run_id, "observer", "0")
        metrics = node.inbox(node.keys.metrics(), schemas.METRICS, capacity=4096)
        weights = node.inbox(node.keys.weights, schemas.WEIGHTS, capacity=64)
        while not stop:
            for _, body in weights.drain():
                lines.write(json.dumps({"weights": body["version"], "delivery_ms": 1000.0 * (time.time() - body["published_at"])}) + "\n")
            for _, body in metrics.drain():
                lines.write(json.dumps({"service": body["service"], "instance": body["instance"], "step": body["step"], "time": body["time"], "values": body["values"]}) + "\n")
            time.sleep(POLL_SECONDS / 2)
        node.close()


def machine_cpu_seconds() -> tuple[float, float]:
    """(busy, idle) CPU seconds of the whole machine since boot."""
    fields = [float(value) for value in Path("/proc/stat").read_text().split("\n")[0].split()[1:]][BUSY_FIELDS]
    ticks = os.sysconf("SC_CLK_TCK")
    idle = sum(fields[i] for i in IDLE_FIELDS)
    return (sum(fields) - idle) / ticks, idle / ticks


def own_cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have ended."""
    return sum(getattr(resource.getrusage(who), field) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for field in ("ru_utime", "ru_stime"))


def run_mode(mode: Mode, updates: int, root: Path, overrides: list[str]) -> Figures:
    run_dir = RunDir(root / mode.label.replace(",", "").replace(" ", "-"))
    local = load_config("gridworld", "local", overrides)
    rollout = local.ppo.rollout_steps * local.actor.envs_per_actor
    run = load_config("gridworld", "local", [*BENCHMARK_SETTINGS, *overrides, f"ppo.total_env_steps={rollout * mode.actors * (updates + WARMUP_UPDATES)}"])
    run.actor.actors = mode.actors
    run.learner.sync = mode.sync
    run_dir.prepare(run)
    launcher = Launcher(run, run_dir, in_process=mode.in_process, quiet=True, record=False, view=False)
    recording = run_dir.path / "observed.jsonl"
    observer = subprocess.Popen([sys.executable, __file__, "--observe", launcher.endpoint, run_dir.run_id, str(recording)])
    busy_before, own_before, started = machine_cpu_seconds()[0], own_cpu_seconds(), time.perf_counter()
    try:
        launcher.start()
    finally:
        observer.send_signal(signal.SIGTERM)
        observer.wait()
    wall = time.perf_counter() - started
    other = (machine_cpu_seconds()[0] - busy_before) - (own_cpu_seconds() - own_before)
    return summarise([json.loads(line) for line in recording.read_text().splitlines()], wall, other / wall)


def summarise(records: list[dict], wall: float, other_cores: float) -> Figures:
    learner = sorted((r for r in records if r.get("service") == "learner"), key=lambda r: r["step"])
    steady = learner[WARMUP_UPDATES - 1:]
    first, last = steady[0], steady[-1]
    rate = (last["values"]["env_steps"] - first["values"]["env_steps"]) / (last["time"] - first["time"])
    actors = [r for r in records if r.get("service") == "actor"]
    pickups = [r["values"]["weights_latency_ms"] for r in actors if r["values"]["version"] >= WARMUP_UPDATES]
    last_idle = {r["instance"]: r["values"].get("idle_fraction", math.nan) for r in sorted(actors, key=lambda r: r["time"])}
    return Figures(
        steps_per_second=rate,
        update_seconds_per_1000_steps=statistics.mean(r["values"]["update_seconds_per_1000_steps"] for r in steady),
        delivery_ms=statistics.median(r["delivery_ms"] for r in records if "weights" in r and r["weights"] >= WARMUP_UPDATES),
        pickup_ms=statistics.median(pickups) if pickups else float("nan"),
        lag_mean=statistics.mean(r["values"]["lag_mean"] for r in steady),
        dropped=last["values"].get("dropped/stale", 0.0),
        actors_idle=statistics.mean(last_idle.values()) if last_idle else math.nan,
        updates=len(learner),
        wall_seconds=wall,
        other_cores=other_cores,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, default=20, help="learner updates measured in each mode (after the warm-up)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of every mode's run (repeatable)")
    parser.add_argument("--observe", nargs=3, metavar=("ENDPOINT", "RUN_ID", "OUTPUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.observe:
        observe(args.observe[0], args.observe[1], Path(args.observe[2]))
        return
    local = load_config("gridworld", "local", args.set)
    print(f"grid world, {local.actor.envs_per_actor} envs per actor, rollouts of {local.ppo.rollout_steps} steps, "
          f"{local.ppo.epochs} epochs x {local.ppo.minibatches} minibatches, {local.actor.rollouts_ahead} rollouts ahead"
          f"{' (' + ', '.join(args.set) + ')' if args.set else ''}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    results = {}
    with tempfile.TemporaryDirectory(prefix="actgen-throughput-") as root:
        for mode in MODES:
            results[mode.label] = figures = run_mode(mode, args.updates, Path(root), args.set)
            print(f"  {mode.label:24s} done in {figures.wall_seconds:5.1f} s", flush=True)
    print()
    print(f"{'mode':24s} {'steps/s':>9s} {'update s/1k':>11s} {'delivery ms':>11s} {'pickup ms':>9s} {'lag':>5s} "
          f"{'stale':>5s} {'updates':>7s} {'actors idle':>11s} {'other cores':>11s}")
    for label, f in results.items():
        print(f"{label:24s} {f.steps_per_second:9,.0f} {f.update_seconds_per_1000_steps:11.3f} {f.delivery_ms:11.1f} {f.pickup_ms:9.0f} "
              f"{f.lag_mean:5.2f} {f.dropped:5.0f} {f.updates:7d} {f.actors_idle:11.2f} {f.other_cores:11.2f}")
    in_process = results["in-process, 2 actors"].steps_per_second
    print()
    for label in ("sync, 2 actors", "distributed, 2 actors", "distributed, 1 actor"):
        print(f"{label:22s} against in-process: {results[label].steps_per_second / in_process - 1:+6.1%} steps/s")
    print("delivery: learner's publish to the observer's subscriber; pickup: to an actor adopting it between rollouts;")
    print("other cores: CPU time of processes outside this benchmark during the run, in cores")


if __name__ == "__main__":
    main()
