"""`python -m services.router --bus-config FILE`: a zenoh router, until SIGTERM or Ctrl-C.

zenohd is not pip-installable; a Python session in router mode does the same job (reference
libraries.md B8). The profile says where it listens and which certificates and rules it applies
(deploy/zenoh/router.json5, filled in by deploy/zenoh/make-certs.sh).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.errors import reports_user_errors


@reports_user_errors("actgen router")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.router", description="Run a zenoh router from a json5 profile.")
    parser.add_argument("--bus-config", required=True, metavar="FILE", help="the router's zenoh json5 profile")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    with open_session(BusConfig(config_file=args.bus_config)) as session:
        print(f"actgen router {session.zid()}: serving with {args.bus_config}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
