"""What recording costs the learner: one short distributed run with the recorder off, the same run
with it on, in turn, and the learner's throughput in each.

    python benchmarks/recording.py                       # 2 pairs of runs, grid world, local preset
    python benchmarks/recording.py --pairs 3 --steps 200000
    python benchmarks/recording.py --view                # the viewer on too, in the "on" runs

Each run is the local preset with ground-truth embeddings (no dataset or embedder training to
wait for), rare validation and a small final evaluation, in a fresh run directory, so the runs
differ only in the recorder. The learner's steps/s is its own figure (env steps consumed per
second since its loop began, from its last metrics); the runs of a pair alternate in order, and
the load average before each run is printed, since the machine may be shared. Printed, never
asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from actgen.config import load_config
from actgen.record.reader import message_count, read_messages, recording_files
from actgen.runs import RunDir
from services.launch.launcher import Launcher

BENCHMARK_OVERRIDES = [
    "embedding.method=ground_truth",
    "evaluator.every_versions=100000",
    "evaluator.val_episodes=64",
    "evaluator.final_episodes=64",
    "record.spawn_viewer=false",
]


def one_run(root: Path, steps: int, record: bool, view: bool, index: int) -> dict:
    """Run once in a fresh directory; the learner's last metrics, wall time and what was recorded."""
    run = load_config("gridworld", "local", [*BENCHMARK_OVERRIDES, f"ppo.total_env_steps={steps}", f"ppo.lr_env_steps={steps}"])
    run_dir = RunDir(root / f"run-{index}-{'on' if record else 'off'}").prepare(run)
    load = os.getloadavg()[0]
    started = time.perf_counter()
    launcher = Launcher(run, run_dir, quiet=True, record=record, view=view)
    results = launcher.start()
    figures = {"record": record, "load": load, "wall_s": time.perf_counter() - started, "env_steps": results["env_steps"],
               "steps_per_second": launcher.progress.learner["steps_per_second"]}
    if record:
        files = recording_files([run_dir.record_dir()])
        figures["mcap_mb"] = sum(path.stat().st_size for path in files) / 1e6
        figures["messages"] = message_count(files)
        figures["recorder_cpu_s"] = last_metric(files, "metrics/recorder/0", "process_cpu_seconds")
        if view:
            figures["viewer_cpu_s"] = last_metric(files, "metrics/viewer/0", "process_cpu_seconds")
    shutil.rmtree(run_dir.path)
    return figures


def last_metric(files: list[Path], topic: str, name: str) -> float:
    """The last value of one metric a service published, as recorded."""
    values = [message.body()["values"][name] for message in read_messages(files) if message.topic == topic]
    return values[-1]


def describe(figures: dict) -> str:
    line = (f"  recorder {'on ' if figures['record'] else 'off'}  learner {figures['steps_per_second']:8,.0f} steps/s   "
            f"{figures['env_steps']:,} env steps in {figures['wall_s']:5.1f} s   load before {figures['load']:.2f}")
    if figures["record"]:
        line += (f"\n    recorded {figures['mcap_mb']:.1f} MB, {figures['messages']:,} messages; the recorder process used "
                 f"{figures['recorder_cpu_s']:.1f} CPU-s ({figures['recorder_cpu_s'] / figures['wall_s']:.1%} of one core over the run)")
    if "viewer_cpu_s" in figures:
        line += f"; the viewer {figures['viewer_cpu_s']:.1f} CPU-s ({figures['viewer_cpu_s'] / figures['wall_s']:.1%})"
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=2, help="pairs of runs (recorder off, recorder on)")
    parser.add_argument("--steps", type=int, default=100_000, help="env steps of each run")
    parser.add_argument("--view", action="store_true", help="the viewer on too, in the runs with the recorder on")
    args = parser.parse_args()
    print(f"recording cost: gridworld/local, {args.steps:,} env steps a run, {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    ratios = []
    with tempfile.TemporaryDirectory(prefix="actgen-recording-") as root:
        for pair in range(args.pairs):
            order = (False, True) if pair % 2 == 0 else (True, False)
            runs = {record: one_run(Path(root), args.steps, record, args.view and record, 2 * pair + i) for i, record in enumerate(order)}
            ratio = runs[True]["steps_per_second"] / runs[False]["steps_per_second"]
            ratios.append(ratio)
            print(f"pair {pair + 1}:")
            for record in order:
                print(describe(runs[record]))
            print(f"  on / off = {ratio:.3f}  ({100 * (1 - ratio):+.1f}% cost)")
    mean = sum(ratios) / len(ratios)
    print(f"mean on / off over {len(ratios)} pairs: {mean:.3f} ({100 * (1 - mean):+.1f}% cost); pairs: {', '.join(f'{r:.3f}' for r in ratios)}")


if __name__ == "__main__":
    main()
