"""`python -m services.router --bus-config FILE [--run DIR]`: a zenoh router, until SIGTERM or Ctrl-C.

zenohd is not pip-installable; a Python session in router mode does the same job (reference
libraries.md B8). The profile says where it listens and which certificates and rules it applies
(deploy/zenoh/router.json5, filled in by deploy/zenoh/make-certs.sh). With `--run`, it takes in no
message larger than that run's transport limit (`actgen.message_sizes`), as the launcher's router does.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.errors import reports_user_errors
from actgen.message_sizes import transport_limit_mib
from actgen.runs import RunDir


@reports_user_errors("actgen router")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.router", description="Run a zenoh router from a json5 profile.")
    parser.add_argument("--bus-config", required=True, metavar="FILE", help="the router's zenoh json5 profile")
    parser.add_argument("--run", type=Path, metavar="DIR",
                        help="the run directory (its config.json): refuse messages over that run's transport limit, not only the schemas'")
    args = parser.parse_args(argv)
    limit = transport_limit_mib(RunDir(args.run).read_config()) if args.run else None
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    with open_session(BusConfig(config_file=args.bus_config, max_message_mib=limit)) as session:
        largest = f"{limit:.1f} MiB (the run's limit)" if limit else "the schemas' limit"
        print(f"actgen router {session.zid()}: serving with {args.bus_config}, messages up to {largest}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
