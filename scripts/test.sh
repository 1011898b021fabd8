#!/usr/bin/env bash
# The test command: set up what is missing, lint, then run the suite on the CPU. Tests marked
# slow (minutes of real training: the encoder probe check, the LeRobot train-and-roll-out loop)
# run with `bash scripts/test.sh -m slow`; any pytest arguments given replace the default filter.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
export HF_HUB_OFFLINE=1
[ $# -gt 0 ] || set -- -m "not slow"
exec .venv/bin/python -m pytest -q "$@"
