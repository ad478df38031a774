#!/usr/bin/env bash
# One command: install catbench (CPU torch pinned) and run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q torch==2.13.0 -e ".[dev,ray]"
python -m ruff check catbench tests scripts
python -m pytest -q "$@"
