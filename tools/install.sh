#!/usr/bin/env bash
# Create .venv (unless a virtualenv is already active) and install mavtrack into it.
#   bash tools/install.sh            # everything the tool does: mavtrack[all] (train, record, results)
#   bash tools/install.sh dev,bench  # mavtrack[all] and these extras
#   bash tools/install.sh core       # the core alone (fly, sim; no torch): a companion computer
# TORCH_SPEC picks the torch requirement installed first (default: the CPU build 2.13.0
# that the project's machines carry); elsewhere set TORCH_SPEC=torch, or skip this script
# and `pip install -e ".[all]"` as usual.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
if [ -z "${VIRTUAL_ENV:-}" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
export PIP_DISABLE_PIP_VERSION_CHECK=1
python -m pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
if [ "$extras" = core ]; then
  spec="."
  check="mavtrack, sim"
else
  python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}" 2>&1 | grep -v '^WARNING: Location' || true
  spec=".[all${extras:+,$extras}]"
  check="torch, gymnasium, rerun, mavtrack, sim"
fi
python -m pip install -q -e "$spec" 2>&1 | grep -vE '^WARNING: Location|BuildBackendWarning|^ ' || true
python -c "import $check" || { echo "mavtrack failed to install" >&2; exit 1; }
echo "mavtrack installed in $(python -c 'import sys; print(sys.prefix)')"
