#!/usr/bin/env bash
# The test command: set up what is missing, lint, then run the whole suite on the CPU.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
export HF_HUB_OFFLINE=1
exec .venv/bin/python -m pytest -q "$@"
