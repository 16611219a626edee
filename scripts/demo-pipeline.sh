#!/usr/bin/env bash
# The pipeline demo: a scripted operator drives the simulated arm for 10 s; the log is then inspected.
set -euo pipefail
ASSISTIO_WITH_TORCH=0 source "$(dirname "$0")/_env.sh"
cd "$ROOT"
assistio run sims/demo/demo.toml --record demo.mcap
assistio inspect demo.mcap
