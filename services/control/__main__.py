"""`deploy/control.sh finish|stop --run DIR`: ask the launcher running DIR to end its run.

finish: training ends now, the final evaluation runs and results.json is written (the launcher
exits with 0). stop: every service stops at once, without results (the launcher exits with 2).
Exit status here: 0 when the launcher was reached, 2 when it could not be.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import POLL_SECONDS, Node
from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.errors import UserError, reports_user_errors
from actgen.runs import RunDir

REACH_SECONDS = 10.0
"""How long to look for the launcher's liveliness token on its bus."""
FLUSH_SECONDS = 0.5
"""Time for the command to leave before the session closes."""


def send(run_dir: Path, command: str, reason: str) -> None:
    endpoint, run_id = RunDir(run_dir).read_launcher_address()
    with open_session(BusConfig(mode="client", connect=[endpoint], listen=[])) as session:
        node = Node(session, run_id, "control", "0")
        try:
            launcher = node.watch("launcher")
            deadline = time.monotonic() + REACH_SECONDS
            while "0" not in launcher.poll():
                if time.monotonic() > deadline:
                    raise UserError(f"no launcher answers at {endpoint} for {run_dir}")
                time.sleep(POLL_SECONDS * 10)
            node.publisher(node.keys.control, reliable=True).put(encode(schemas.CONTROL, {"command": command, "reason": reason}))
            time.sleep(FLUSH_SECONDS)
        finally:
            node.close()


@reports_user_errors("actgen")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="deploy/control.sh", description="Ask a running launcher to end its run.")
    parser.add_argument("command", choices=("finish", "stop"), help="finish: evaluate and write results now; stop: end without results")
    parser.add_argument("--run", required=True, type=Path, metavar="DIR", help="the run directory the launcher is running")
    parser.add_argument("--reason", default="asked from the command line")
    args = parser.parse_args(argv)
    send(args.run, args.command, args.reason)
    print(f"actgen: asked the run in {args.run} to {args.command}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
