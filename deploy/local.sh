#!/usr/bin/env bash
# Runs one actgen run on this machine: datasets, embedder, learner, actors and evaluator on a
# loopback zenoh bus, then prints train / validation / test scores. Sets itself up on first use.
#   deploy/local.sh [--env gridworld] [--preset local] [--actors 2] [--run DIR] [--sync] [--in-process]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/bootstrap.sh"
cd "$root"
exec python -m services.launch "$@"
