#!/usr/bin/env bash
# One command: install catbench (CPU torch pinned), run ruff and the test suite, then the project's re-run of every
# leaderboard entry (`leaderboard reverify`: the statuses the board shows; docs/leaderboard.md). With arguments, only
# pytest runs, on them.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q torch==2.13.0 -e ".[dev,ray]"
python -m ruff check catbench tests scripts
python -m pytest -q "$@"
[[ $# -eq 0 ]] || exit 0
womd="${CATBENCH_SCENARIOS:-../shared/data/womd_cat500/raw_scenes_500.tar.xz}"
if [[ -e "$womd" ]]; then
    python -m catbench leaderboard reverify --workers 2 --bank "$womd"
elif [[ "${CI:-}" == true ]]; then
    echo "leaderboard reverify: the WOMD scenes are missing ($womd); CI re-runs every entry" >&2
    exit 1
else
    echo "leaderboard reverify: skipped (no WOMD scenes at $womd; CI runs it)"
fi
