"""The `actgen` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from actgen.errors import UserError

Command = Callable[[argparse.Namespace], int]


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.command(args)
    except UserError as error:
        print(f"actgen: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("actgen: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="actgen", description="Reinforcement learning with actions never seen in training.")
    commands = parser.add_subparsers(required=True, metavar="COMMAND")

    datasets = commands.add_parser("datasets", help="generate (or finish) the action datasets of an environment")
    _add_run_options(datasets)
    datasets.set_defaults(command=_datasets)

    embed = commands.add_parser("embed", help="train the action embedder and write the embeddings of every action")
    _add_run_options(embed)
    embed.set_defaults(command=_embed)

    evaluate = commands.add_parser("eval", help="evaluate a run's trained policy again, on any split")
    evaluate.add_argument("--run", required=True, type=Path, metavar="DIR", help="a run directory with a trained policy")
    evaluate.add_argument("--split", default="test", choices=("train", "val", "test"))
    evaluate.add_argument("--episodes", type=int, default=None, help="episodes to run (default: the run's final evaluation count)")
    evaluate.add_argument("--weights", default="best", choices=("best", "latest"),
                          help="the best validated version (default) or the learner's latest checkpoint")
    evaluate.set_defaults(command=_eval)
    return parser


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="gridworld, recommender, create or stacking")
    parser.add_argument("--preset", default="local", help="smoke, local or paper (default: local)")
    parser.add_argument("--run", required=True, type=Path, metavar="DIR", help="the run directory (created if needed)")
    parser.add_argument("--seed", type=int, default=None, help="the run's seed (default: the preset's)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config field, such as --set ppo.lr=3e-4 (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _prepare_run(args: argparse.Namespace):
    from actgen.config import load_config
    from actgen.runs import prepare_run_dir

    config = load_config(args.env, args.preset, args.overrides, seed=args.seed)
    prepare_run_dir(args.run, config)
    return config


def _datasets(args: argparse.Namespace) -> int:
    from actgen.envs.suite import get_suite

    config = _prepare_run(args)
    get_suite(config.env).generate_datasets(config, args.run, progress=not args.quiet)
    print(f"datasets ready in {args.run / 'datasets'}")
    return 0


def _embed(args: argparse.Namespace) -> int:
    import torch

    from actgen.embedding.pipeline import build_embeddings

    config = _prepare_run(args)
    torch.set_num_threads(config.embedding.torch_threads)
    build_embeddings(config, args.run, progress=not args.quiet)
    return 0


def _eval(args: argparse.Namespace) -> int:
    from actgen.config import load_saved_config
    from actgen.embedding.table import EmbeddingTable
    from actgen.policy.evaluate import SplitEvaluator
    from actgen.runs import CONFIG_FILE, load_policy_weights

    config = load_saved_config(args.run / CONFIG_FILE)
    table = EmbeddingTable.load(args.run / "embeddings.npz")
    version, tensors = load_policy_weights(args.run, args.weights)
    episodes = args.episodes or config.evaluator.final_episodes
    if episodes < 1:
        raise UserError("--episodes must be at least 1")
    result = SplitEvaluator(config, table)(tensors, args.split, episodes)
    print(f"{config.env} {args.split} ({args.weights} weights, version {version}): {result.score:.4f} ± {result.ci95:.4f} "
          f"over {result.episodes} episodes (mean return {result.episode_return:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
