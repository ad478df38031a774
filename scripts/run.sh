#!/usr/bin/env bash
# One command: install catbench (CPU torch pinned) and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q torch==2.13.0 -e .
python -m catbench run "$@"
