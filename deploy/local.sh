#!/usr/bin/env bash
# Runs one actgen run on this machine: datasets, embedder, learner, actors and evaluator on a
# loopback zenoh bus, then prints train / validation / test scores. Sets itself up on first use.
# A service that dies or hangs is restarted (with back-off, at most supervision.max_restarts times).
#   deploy/local.sh [--env gridworld] [--preset local] [--actors 2] [--run DIR] [--sync] [--in-process]
#   deploy/local.sh --help      every option, its default, the exit statuses and examples
# Exit status: 0 the run finished, 1 it failed (a service kept dying), 2 a user error, 130 interrupted.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/bootstrap.sh"
# The launcher runs from the repository root; a relative --run is taken from where we were started.
export ACTGEN_CALLER_DIR="$PWD"
cd "$root"
exec python -m services.launch "$@"
