#!/usr/bin/env bash
# The test command: sets up .venv on first use, then runs the test suite (fast tests only;
# pass `-m slow` for the long ones). Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/bootstrap.sh"
cd "$root"
export RERUN=off
exec python -m pytest "$@"
