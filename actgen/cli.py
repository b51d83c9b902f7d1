"""The `actgen` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from actgen.envs.registry import env_help
from actgen.errors import UserError, reports_user_errors

Command = Callable[[argparse.Namespace], int]

DESCRIPTION = """\
Reinforcement learning with actions never seen in training.

To train (the main job): deploy/local.sh --env gridworld --preset local
  runs every step below as services on this machine and prints train / validation / test scores
  (deploy/local.sh --help for its options). The commands here run one step at a time, or work
  on a run that is done."""

EPILOG = """\
examples:
  actgen datasets --env gridworld --preset smoke --run runs/try
  actgen embed --env gridworld --preset smoke --run runs/try
  actgen eval --run runs/gridworld-local-s1 --split test --episodes 500
  actgen baseline --env stacking --policy heuristic --run runs/stacking-heuristic --episodes 200
  actgen replay runs/gridworld-local-s1/record

exit status: 0 done, 2 a user error (a bad flag, config or file), 130 interrupted."""

RESTART_HELP = ("start the run over: delete the run directory's outputs (config, datasets, embedder, checkpoints, "
                "results, logs, recording) first; without it, settings other than the saved ones are refused")
"""The help of --restart, for every command that prepares a run directory."""


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    return value


@reports_user_errors("actgen")
def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.command(args)
    except KeyboardInterrupt:
        print("actgen: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="actgen", description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(required=True, metavar="COMMAND", title="commands (each has its own --help)")

    datasets = commands.add_parser("datasets", help="generate (or finish) the action datasets of an environment")
    _add_run_options(datasets)
    datasets.set_defaults(command=_datasets)

    embed = commands.add_parser("embed", help="train the action embedder and write the embeddings of every action")
    _add_run_options(embed)
    embed.set_defaults(command=_embed)

    evaluate = commands.add_parser("eval", help="evaluate a run's trained policy again, on any split")
    source = evaluate.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", type=Path, metavar="DIR", help="a run directory with a trained policy")
    source.add_argument("--from-mcap", type=Path, nargs="+", metavar="FILE",
                        help="a recording of the run (.mcap files, or its record/ directory): its config, embeddings and weights")
    evaluate.add_argument("--split", default="test", choices=("train", "val", "test"))
    evaluate.add_argument("--episodes", type=positive_int, default=None, help="episodes to run, at least 1 (default: the run's final evaluation count)")
    evaluate.add_argument("--weights", default="best", choices=("best", "latest"),
                          help="with --run: the best validated version (default) or the learner's latest checkpoint")
    evaluate.add_argument("--version", type=int, default=None, metavar="N",
                          help="with --from-mcap: the recorded weights version to evaluate (default: the last recorded)")
    evaluate.set_defaults(command=_eval)

    baseline = commands.add_parser("baseline", help="score a scripted player (such as random or heuristic) on every split, into results.json")
    _add_run_options(baseline)
    baseline.add_argument("--policy", required=True, metavar="NAME", help="the scripted player (stacking: random, heuristic; create: random, scripted)")
    baseline.add_argument("--episodes", type=positive_int, default=None,
                          help="episodes per split, at least 1 (default: the preset's final evaluation count)")
    baseline.set_defaults(command=_baseline)

    replay = commands.add_parser("replay", help="turn a recorded run (MCAP) into a rerun recording, as the live viewer does")
    replay.add_argument("files", type=Path, nargs="+", metavar="FILE", help=".mcap files of one run, or its record/ directory")
    replay.add_argument("--rrd", type=Path, default=None, metavar="OUT",
                        help="the .rrd to write (default: X.rrd beside X.mcap, or replay.rrd beside a record/ directory)")
    replay.add_argument("--rerun-url", default=None, metavar="URL",
                        help="also stream to this running rerun viewer, such as rerun+http://127.0.0.1:9876/proxy")
    replay.add_argument("--quiet", action="store_true", help="no progress bar")
    replay.set_defaults(command=_replay)

    plot = commands.add_parser("plot", help="draw a run's learning curves as PNG files, from its metrics tables")
    plot.add_argument("--run", required=True, type=Path, metavar="DIR", help="a run directory (its metrics/ tables), finished or not")
    plot.add_argument("--out", type=Path, default=None, metavar="DIR", help="where to write the figures (default: the run's plots/)")
    plot.set_defaults(command=_plot)

    salvage = commands.add_parser("salvage", help="recover an MCAP file the recorder could not finish (it was killed)")
    salvage.add_argument("file", type=Path, metavar="FILE", help="an unfinished .mcap (or .mcap.partial) file")
    salvage.add_argument("--out", type=Path, default=None, metavar="OUT",
                         help="where to write the recovered file (default: FILE without .partial, or FILE.salvaged.mcap)")
    salvage.set_defaults(command=_salvage)

    report = commands.add_parser("report", help="gather finished runs into a table against the paper's numbers, with figures")
    report.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run directories (with results.json)")
    report.add_argument("--out", type=Path, required=True, metavar="DIR", help="where to write report.md and the figures (PNG and SVG)")
    report.set_defaults(command=_report)
    return parser


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, metavar="ENV", help=env_help())
    parser.add_argument("--preset", default="local", help="smoke, local or paper (default: local)")
    parser.add_argument("--run", required=True, type=Path, metavar="DIR", help="the run directory (created if needed; relative to the current directory)")
    parser.add_argument("--seed", type=int, default=None, help="the run's seed (default: the preset's)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config field, such as --set ppo.lr=3e-4 (repeatable)")
    parser.add_argument("--restart", action="store_true", help=RESTART_HELP)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _prepare_run(args: argparse.Namespace, check: bool = False):
    """The run's config, saved in its directory; with `check`, refused first if the env cannot run it."""
    from actgen.config import load_config
    from actgen.envs.suite import get_suite
    from actgen.runs import RunDir

    config = load_config(args.env, args.preset, args.overrides, seed=args.seed)
    if check:
        get_suite(config.env).check(config)
    RunDir(args.run).prepare(config, restart=args.restart, announce=True)
    return config


def _datasets(args: argparse.Namespace) -> int:
    from actgen.envs.suite import get_suite
    from actgen.runs import RunDir

    config = _prepare_run(args)
    get_suite(config.env).generate_datasets(config, args.run, progress=not args.quiet)
    print(f"datasets ready in {RunDir(args.run).datasets_dir.resolve()}")
    return 0


def _embed(args: argparse.Namespace) -> int:
    import torch

    from actgen.embedding.pipeline import build_embeddings
    from actgen.envs.suite import get_suite

    config = _prepare_run(args, check=True)
    torch.set_num_threads(config.embedding.torch_threads)
    build_embeddings(config, get_suite(config.env), args.run, progress=not args.quiet)
    return 0


def _eval(args: argparse.Namespace) -> int:
    from actgen.policy.evaluate import SplitEvaluator

    if args.from_mcap:
        config, table, version, tensors = _recorded_policy(args)
        which = "recorded weights"
    else:
        config, table, version, tensors = _run_policy(args)
        which = f"{args.weights} weights"
    episodes = config.evaluator.final_episodes if args.episodes is None else args.episodes
    result = SplitEvaluator(config, table)(tensors, args.split, episodes)
    print(f"{config.env} {args.split} ({which}, version {version}): {result.score:.4f} ± {result.ci95:.4f} "
          f"over {result.episodes} episodes (mean return {result.episode_return:.4f})")
    return 0


def _baseline(args: argparse.Namespace) -> int:
    from actgen.baseline import run_baseline
    from actgen.runs import RunDir

    config = _prepare_run(args)
    episodes = config.evaluator.final_episodes if args.episodes is None else args.episodes

    def announce(split, result) -> None:
        print(f"{config.env} {args.policy} {split}: {result.score:.4f} ± {result.ci95:.4f} "
              f"(95% {result.interval} interval) over {result.episodes} episodes (mean return {result.episode_return:.4f})", flush=True)

    run_baseline(config, RunDir(args.run), args.policy, episodes, announce)
    print(f"wrote {RunDir(args.run).results}")
    return 0


def _run_policy(args: argparse.Namespace):
    from actgen.embedding.table import EmbeddingTable
    from actgen.ppo.learner import run_policy_weights
    from actgen.runs import RunDir

    if args.version is not None:
        raise UserError("--version goes with --from-mcap; with --run, choose --weights best or latest")
    run_dir = RunDir(args.run)
    config = run_dir.read_config()
    table = EmbeddingTable.load(run_dir.embeddings)
    version, tensors = run_policy_weights(run_dir, args.weights)
    return config, table, version, tensors


def _recorded_policy(args: argparse.Namespace):
    from actgen.record.reader import recording_files
    from actgen.record.replay import recorded_policy

    policy = recorded_policy(recording_files(args.from_mcap), args.version)
    return policy.config, policy.table, policy.version, policy.tensors


def _replay(args: argparse.Namespace) -> int:
    from actgen.fileio import ensure_writable_dir
    from actgen.record.reader import recording_files
    from actgen.record.replay import replay

    files = recording_files(args.files)
    rrd = args.rrd or _default_rrd(args.files[0])
    ensure_writable_dir(rrd.parent)
    report = replay(files, rrd, args.rerun_url, progress=not args.quiet)
    shown = ", ".join(f"{count} {kind}" for kind, count in sorted(report.received.items()))
    print(f"replayed {len(files)} file(s) into {report.rrd}: {shown or 'nothing to show'}")
    if report.rejected:
        print(f"skipped invalid messages: {', '.join(f'{count} {reason}' for reason, count in sorted(report.rejected.items()))}")
    return 0


def _default_rrd(recording: Path) -> Path:
    """`X.rrd` beside `X.mcap`; `<run>/replay.rrd` for a run's record directory."""
    if recording.is_dir():
        return recording.parent / "replay.rrd"
    return recording.with_suffix(".rrd")


def _plot(args: argparse.Namespace) -> int:
    from actgen.record.metrics_table import read_metrics
    from actgen.record.plots import plot_curves
    from actgen.runs import RunDir

    run_dir = RunDir(args.run)
    if not run_dir.metrics_dir.is_dir():
        raise UserError(f"no metrics tables in {run_dir.metrics_dir}: is {run_dir} a run directory?")
    table = read_metrics(run_dir.metrics_dir)
    written = plot_curves(table, args.out or run_dir.plots_dir)
    if not written:
        raise UserError(f"the metrics tables in {run_dir.metrics_dir} hold no metric of the learning curves yet")
    print(f"wrote {len(written)} figure(s) from {len(table)} metric values: {', '.join(str(path) for path in written)}")
    return 0


def _salvage(args: argparse.Namespace) -> int:
    from actgen.record.reader import salvage

    report = salvage(args.file, args.out)
    print(f"recovered {report.messages} messages on {report.channels} channels into {report.output} (reading stopped at {report.stopped_by})")
    return 0


def _report(args: argparse.Namespace) -> int:
    from actgen.report import write_report

    report = write_report(args.runs, args.out)
    print(report.markdown.read_text(), end="")
    print(f"wrote {report.markdown} and {len(report.figures)} figure files in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
