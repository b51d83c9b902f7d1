#!/usr/bin/env bash
# Asks the launcher running a run directory to end its run (see services/control).
#   deploy/control.sh finish --run DIR   training ends now; final evaluation, results.json
#   deploy/control.sh stop --run DIR     every service stops at once, no results
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/bootstrap.sh"
cd "$root"  # a relative DIR means what it means to deploy/local.sh
exec python -m services.control "$@"
