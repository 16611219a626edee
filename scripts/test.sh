#!/usr/bin/env bash
# The test suite: the emulated-device tests, no hardware needed. Arguments go to pytest.
set -euo pipefail
source "$(dirname "$0")/_env.sh"
cd "$ROOT"
status=0
"$VENV/bin/python" -m pytest "$@" || status=$?
if [ "$status" -eq 5 ]; then
  echo "pytest collected no tests: that is a failure" >&2
  exit 1
fi
exit "$status"
