"""`deploy/local.sh [--env gridworld] [--preset local] [--actors 2] [--run DIR] [--sync] [--in-process]
[--no-record] [--no-view] [--rerun-url URL]`.

Exit status: 0 when the run finished (results.json written), 1 when it failed (a service kept
dying), 2 on a user error (a bad flag, config or file), 130 when interrupted.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from actgen.config import load_config
from actgen.envs.registry import env_help
from actgen.envs.suite import get_suite
from actgen.errors import UserError, reports_user_errors
from actgen.runs import RunDir
from services.launch.launcher import Launcher, results_table
from services.launch.supervise import RunFailed


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt


@reports_user_errors("actgen")
def main(argv: list[str] | None = None) -> int:
    # SIGTERM stops a run as Ctrl-C does; SIGINT too when the shell started us with it ignored.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    parser = argparse.ArgumentParser(prog="deploy/local.sh", description="Run every actgen service of one run on this machine.")
    parser.add_argument("--env", default="gridworld", metavar="ENV", help=f"{env_help()} (default: gridworld)")
    parser.add_argument("--preset", default="local")
    parser.add_argument("--actors", type=int, default=None, help="actor processes (default: the preset's)")
    parser.add_argument("--run", type=Path, default=None, metavar="DIR", help="run directory (default: runs/<env>-<preset>-s<seed>)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--sync", action="store_true", help="no policy lag: the learner waits for every actor")
    parser.add_argument("--in-process", action="store_true", help="every service as a thread of this process (implies --sync)")
    parser.add_argument("--no-record", action="store_true", help="no MCAP recording of the run (runs/<run>/record/)")
    parser.add_argument("--no-view", action="store_true", help="no rerun view of the run (live, and runs/<run>/view.rrd)")
    parser.add_argument("--rerun-url", default=None, metavar="URL", help="stream the view to this running rerun viewer, "
                        "such as rerun+http://127.0.0.1:9876/proxy (default: start one where there is a display)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        run = load_config(args.env, args.preset, args.overrides, seed=args.seed)
        get_suite(run.env).check(run)
        if args.actors is not None:
            if args.actors < 1:
                raise UserError("--actors must be at least 1")
            run.actor.actors = args.actors
        run.learner.sync = run.learner.sync or args.sync or args.in_process
        if args.rerun_url:
            run.record.rerun_url = args.rerun_url
        run_dir = RunDir(args.run or Path("runs") / f"{run.env}-{run.preset}-s{run.seed}").prepare(run)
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
