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
# Two workers, one test module each at a time (module fixtures such as a shared simulator
# stay in one process): most tests wait on loopback flights in vehicle time, so two keep
# both cores busy. --durations lists the 15 slowest tests after the summary.
python -m pytest -q -n "${PYTEST_WORKERS:-2}" --dist loadfile --durations=15 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
