#!/usr/bin/env bash
# Publish Table 2 v2 (issue 28, part 4) once all 36 runs are in leaderboard/results/table2_v2 (`collect-v2`):
#
#   bash scripts/table2_v2_publish.sh submit WOMD_BANK   the four table2-* policy entries from the v2 runs' final
#                                                       evaluations, each re-run in full before it is written
#   git commit ...                                      (verification is of a commit)
#   bash scripts/table2_v2_publish.sh verify WOMD_BANK   in a clean clone of HEAD: `leaderboard verify --limit 10` of
#                                                       each table2-* entry (every seed; a skipped seed or a
#                                                       disagreement fails), then `leaderboard reverify --full
#                                                       --write`; the marked entries and status.json are copied back
#                                                       here and the board re-rendered, ready to commit
set -euo pipefail
usage="usage: table2_v2_publish.sh submit|verify WOMD_BANK"
mode="${1:?$usage}"
[[ "$mode" == submit || "$mode" == verify ]] || { echo "$usage" >&2; exit 2; }
bank="$(realpath -e "${2:?$usage}")"
cd "$(dirname "$0")/.."
results=leaderboard/results/table2_v2
lb() { python -m catbench leaderboard "$@"; }
case "$mode" in
submit)
    missing="$(python -c 'import json,sys; print(" ".join(json.load(open(sys.argv[1]))["missing_runs"]))' \
        "$results/summary.json")"
    [[ -z "$missing" ]] || { echo "$results: runs not finished: $missing" >&2; exit 2; }
    lb submit --results "$results" --name 'table2-{pipeline}' --force --workers 2 --bank "$bank" --description \
        "TD3 trained by the {pipeline} pipeline: Table 2 v2 (bench training --protocol cpu-v2, 150k steps), final policy"
    ;;
verify)
    [[ -z "$(git status --porcelain -- catbench assets leaderboard)" ]] \
        || { echo "table2_v2_publish.sh: commit catbench/, assets/ and leaderboard/ first" >&2; exit 2; }
    clone="$(mktemp -d "${TMPDIR:-/tmp}/catbench-publish-XXXXXX")"
    trap 'rm -rf "$clone"' EXIT
    git clone -q --no-local . "$clone"
    (
        cd "$clone"  # `python -m catbench` runs the clone's code: the current directory comes first on sys.path
        for entry in leaderboard/submissions/policy/table2-*.json; do
            lb verify "$entry" --limit 10 --bank "$bank" | tee "$clone/verify.log"
            ! grep -q "skipped:" "$clone/verify.log" || { echo "$entry: a seed was skipped" >&2; exit 1; }
        done
        lb reverify --full --workers 2 --write --bank "$bank"
    )
    cp "$clone"/leaderboard/submissions/policy/*.json leaderboard/submissions/policy/
    cp "$clone"/leaderboard/submissions/generator/*.json leaderboard/submissions/generator/
    cp "$clone/leaderboard/status.json" leaderboard/
    lb render --bank "$bank"
    ;;
esac
