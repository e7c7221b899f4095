#!/usr/bin/env bash
# Install mavtrack with its test extras (into .venv unless a virtualenv is active), then
# lint and run the whole test suite. This is the README's test command; .ci/run calls it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh dev,bench,mavsdk,ray,results  # and mavtrack[all]
[ -n "${VIRTUAL_ENV:-}" ] || . .venv/bin/activate
python -m ruff check .
echo "== machine and numerics =="
python -m mavtrack.learn.machine
set +e
python -m pytest -q --durations=15 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
