#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install the project with its
# test extra, at the versions pinned in constraints.txt (the ones the tests passed with; refresh
# them with scripts/lock.sh). Idempotent: reinstalls when pyproject.toml or constraints.txt
# change. Needs python3 >= 3.11 with venv, and PyPI reachable.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)" >&2
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(cat pyproject.toml constraints.txt | sha1sum | cut -c1-12)
if [ ! -f "$stamp" ]; then
  echo "setup: installing aerosonde-ftc and its dependencies (constraints.txt) into .venv" >&2
  .venv/bin/python -m pip install --quiet --upgrade pip >&2
  .venv/bin/python -m pip install --quiet -c constraints.txt -e '.[test]' >&2
  rm -f .venv/.installed-*
  touch "$stamp"
fi
# Compile the core's kernel (and the evaluator's flights) into numba's cache now (a cold cache
# costs ~1 min of CPU once), so no test, service or evaluator process compiles them on its
# first sample. ~1 s when warm.
.venv/bin/python -c "from ftc_service.core import kernel_status as k; print('setup: ' + k().line)
from ftc_service.evaluation.scenario import _flight_kernel; _flight_kernel()" >&2
