"""`deploy/local.sh`: every service of one run on this machine (`deploy/local.sh --help`).

Exit status: 0 when the run finished (results.json written), 1 when it failed (a service kept
dying), 2 on a user error (a bad flag, config or file), 130 when interrupted.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from actgen.cli import RESTART_HELP, positive_int
from actgen.config import PRESETS
from actgen.envs.registry import env_help
from actgen.errors import reports_user_errors

CALLER_DIR_VARIABLE = "ACTGEN_CALLER_DIR"
"""Where deploy/local.sh was started from (it changes to the repository root): a relative --run is
taken from there."""

DESCRIPTION = """\
Run every actgen service of one run on this machine (datasets, embedder, learner, actors and
evaluator on a loopback zenoh bus), then print train / validation / test scores. Running the
same command again resumes the run; its settings are saved in <run>/config.json."""

EPILOG = """\
exit status:
  0    the run finished: results.json written, scores printed
  1    the run failed (a service kept dying; its log is named)
  2    a user error: a bad flag, config or file, or settings other than the run directory's
  130  interrupted (Ctrl-C or SIGTERM): every service stopped; the same command resumes

examples:
  deploy/local.sh --preset smoke                       a test run of the grid world, about a minute
  deploy/local.sh --env recommender --preset local     the real job on a 2-core laptop
  deploy/local.sh --preset smoke --set ppo.lr=3e-4 --run runs/lr3e-4
  deploy/local.sh --preset smoke --restart             start runs/gridworld-smoke-s1 over"""


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="deploy/local.sh", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG, description=DESCRIPTION)
    parser.add_argument("--env", default="gridworld", metavar="ENV", help=f"{env_help()} (default: gridworld)")
    parser.add_argument("--preset", default="local", help=f"one of {', '.join(PRESETS)}: a test (about a minute), a 2-core "
                        "laptop (at most 30 minutes), the paper's scale (default: local)")
    parser.add_argument("--actors", type=positive_int, default=None, help="actor processes (default: the preset's actor.actors)")
    parser.add_argument("--run", type=Path, default=None, metavar="DIR",
                        help="run directory, relative to the current directory (default: runs/<env>-<preset>-s<seed> in the repository)")
    parser.add_argument("--seed", type=int, default=None, help="the run's seed (default: the preset's)")
    parser.add_argument("--sync", action="store_true", help="no policy lag: the learner waits for every actor")
    parser.add_argument("--in-process", action="store_true", help="every service as a thread of this process (implies --sync)")
    parser.add_argument("--no-record", action="store_true", help="no MCAP recording of the run (<run>/record/)")
    parser.add_argument("--no-view", action="store_true", help="no rerun view of the run (live, and <run>/view.rrd)")
    parser.add_argument("--rerun-url", default=None, metavar="URL", help="stream the view to this running rerun viewer, "
                        "such as rerun+http://127.0.0.1:9876/proxy (default: start one where there is a display)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config field, such as --set ppo.lr=3e-4 (repeatable)")
    parser.add_argument("--embeddings-from", type=Path, default=None, metavar="RUN_DIR",
                        help="use the finished embeddings of another run (same seed, env and embedding settings) "
                             "instead of training the embedder: to compare policies over the same embeddings")
    parser.add_argument("--restart", action="store_true", help=RESTART_HELP)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser


def run_directory(given: Path | None, default: Path) -> Path:
    """The absolute run directory: `given` taken from where the user typed it, else `default`."""
    if given is None:
        return default.resolve()
    return (Path(os.environ.get(CALLER_DIR_VARIABLE) or os.getcwd()) / given).resolve()


@reports_user_errors("actgen")
def main(argv: list[str] | None = None) -> int:
    # SIGTERM stops a run as Ctrl-C does; SIGINT too when the shell started us with it ignored.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    args = _parser().parse_args(argv)
    # Imported once the arguments are parsed, so that --help and a bad flag do not wait for torch.
    from actgen.config import load_config
    from actgen.envs.suite import get_suite
    from actgen.runs import RunDir
    from services.launch.launcher import Launcher, results_table
    from services.launch.supervise import RunFailed

    try:
        actors = [] if args.actors is None else [f"actor.actors={args.actors}"]
        run = load_config(args.env, args.preset, [*args.overrides, *actors], seed=args.seed)
        get_suite(run.env).check(run)
        run.learner.sync = run.learner.sync or args.sync or args.in_process
        if args.rerun_url:
            run.record.rerun_url = args.rerun_url
        path = run_directory(args.run, Path("runs") / f"{run.env}-{run.preset}-s{run.seed}")
        run_dir = RunDir(path).prepare(run, restart=args.restart, announce=True)
        if args.embeddings_from is not None:
            run_dir.adopt_embeddings(run_directory(args.embeddings_from, Path()))
            print(f"actgen: embeddings from {run_dir.adopted_embeddings()['run']} (their embedder's time is not in this run's)", flush=True)
        print(f"actgen: {run.env} / {run.preset} / seed {run.seed}, {run.actor.actors} actors, "
              f"{'in-process' if args.in_process else 'sync' if run.learner.sync else 'distributed'}; run directory {run_dir}", flush=True)
        results = Launcher(run, run_dir, in_process=args.in_process, quiet=args.quiet, record=not args.no_record, view=not args.no_view).start()
    except RunFailed as error:
        print(f"actgen: run failed: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("actgen: interrupted; every service was stopped (run the same command again to resume)", file=sys.stderr)
        return 130
    print(results_table(results))
    if not args.no_record:
        print(f"recorded in {run_dir.record_dir()}; replay it with: actgen replay {run_dir.record_dir()}")
    if not args.no_view:
        print(f"rerun view in {run_dir.view}; open it with: rerun {run_dir.view}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
