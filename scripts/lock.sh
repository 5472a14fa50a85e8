#!/usr/bin/env bash
# Refresh constraints.txt, the pinned versions scripts/setup.sh installs: resolve the project's
# dependencies afresh from pyproject.toml alone (a throw-away venv, the newest versions PyPI
# offers within pyproject's ranges) and pin every installed distribution with ==.
# Run it when pyproject.toml's dependencies change or to take upgrades, then ./run-tests, and
# commit constraints.txt only if they pass. Needs python3 >= 3.11 with venv, and PyPI reachable.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet --upgrade pip >&2
"$tmp/venv/bin/python" -m pip install --quiet -e '.[test]' >&2
{
  echo "# Pinned versions for scripts/setup.sh (pip install -c constraints.txt -e '.[test]')."
  echo "# Written by scripts/lock.sh from pyproject.toml with $("$tmp/venv/bin/python" --version)"
  echo "# on $(uname -sm), $(date -u +%Y-%m-%d). Refresh: bash scripts/lock.sh, ./run-tests, commit."
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable
} > constraints.txt.new
mv constraints.txt.new constraints.txt
echo "lock: wrote constraints.txt ($(grep -c '==' constraints.txt) pins)" >&2
