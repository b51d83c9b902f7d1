#!/usr/bin/env bash
# Creates .venv and installs actgen into it (editable, with test extras) the first time it runs,
# and again whenever pyproject.toml changes. Sourced by deploy/local.sh and scripts/test.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.actgen-installed"

pick_python() {
  for candidate in "${PYTHON:-}" python3.13 python3.12 python3.11 python3; do
    [ -n "$candidate" ] || continue
    if command -v "$candidate" >/dev/null 2>&1 &&
       "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
      echo "$candidate"; return 0
    fi
  done
  echo "actgen: error: Python 3.11 or newer is required (set PYTHON=/path/to/python3.11)" >&2
  return 1
}

want="$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  if [ ! -x "$venv/bin/python" ]; then
    python="$(pick_python)"
    echo "actgen: creating $venv with $python" >&2
    "$python" -m venv "$venv"
  fi
  echo "actgen: installing actgen and its dependencies into $venv (first run takes a minute or two)" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$root[test]" >&2
  echo "$want" >"$stamp"
fi
export PATH="$venv/bin:$PATH"
