"""`deploy/control.sh finish|stop --run DIR [--bus-config FILE]`: ask a running run to end.

finish: training ends now, the final evaluation runs and results.json is written (the launcher
exits with 0). stop: every service stops at once, without results (the launcher exits with 2).

On one machine the command goes to the launcher's router (`DIR/launcher.json`) once the launcher
answers. A multi-host run has no launcher: with `--bus-config` (the operator's profile,
`launcher.json5` from deploy/zenoh/make-certs.sh) it goes through that profile's router once the
learner answers, the service that ends training. Exit status: 0 when reached, 2 when not.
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


def send(run_dir: Path, command: str, reason: str, bus_config: str | None = None) -> None:
    if bus_config:
        bus, run_id, answering, where = BusConfig(config_file=bus_config), RunDir(run_dir).run_id, "learner", f"the router of {bus_config}"
    else:
        endpoint, run_id = RunDir(run_dir).read_launcher_address()
        bus, answering, where = BusConfig(mode="client", connect=[endpoint], listen=[]), "launcher", endpoint
    with open_session(bus) as session:
        node = Node(session, run_id, "control", "0")
        try:
            service = node.watch(answering)
            deadline = time.monotonic() + REACH_SECONDS
            while not service.poll():
                if time.monotonic() > deadline:
                    raise UserError(f"no {answering} of run {run_id} answers at {where}")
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
    parser.add_argument("--bus-config", metavar="FILE", help="a multi-host run: the operator's zenoh profile (deploy/zenoh/launcher.json5)")
    args = parser.parse_args(argv)
    send(args.run, args.command, args.reason, args.bus_config)
    print(f"actgen: asked the run in {args.run} to {args.command}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
