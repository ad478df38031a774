#!/usr/bin/env bash
# Rebuild the project's own leaderboard entries from fresh runs, verify each by re-running it, and re-render the board.
# Usage: bash scripts/refresh_leaderboard.sh [WOMD_BANK]   (runs land under ${CATBENCH_CACHE:-~/.cache/catbench}/lb)
# Without WOMD_BANK only the synthetic-bank entries are rebuilt (what CI verifies); with it the WOMD Table-1 entries
# too (about as long as `bench generation` on the 98 test scenes, twice: once to run, once to verify).
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${CATBENCH_CACHE:-$HOME/.cache/catbench}/lb"
rm -rf "$runs" && mkdir -p "$runs"
methods=raw,rule,m2i,strive,cat1,cat5
lb() { python -m catbench leaderboard "$@"; }

# Synthetic bank (the default bank): generators, and the reference agents as policies (seeds 0 and 1).
python -m catbench bench generation --split test --agents replay,idm,pretrained --methods "$methods" --seed 0 \
    --workers 1 --out "$runs/synthetic-gen"
lb submit --results "$runs/synthetic-gen" --name 'synthetic-{method}'
for agent in replay idm pretrained closed_loop; do
    for seed in 0 1; do python -m catbench eval --agent "$agent" --split test --seed "$seed" --out "$runs/eval-$agent-s$seed"; done
    lb submit --results "$runs/eval-$agent-s0" --results "$runs/eval-$agent-s1" --name "synthetic-$agent"
done
banks=()
if [[ $# -ge 1 ]]; then
    python -m catbench bench generation --bank "$1" --split test --agents replay,idm,pretrained --methods "$methods" \
        --seed 0 --workers 2 --out "$runs/womd-gen"
    lb submit --results "$runs/womd-gen" --name 'womd-{method}'
    banks=(--bank "$1")  # the synthetic (default) bank is always checked too
fi
# Table-2 entries (table2-*) re-run the seeds whose policy files are in the repository (verify names the others).
for file in leaderboard/submissions/*/*.json; do
    bank=()
    case "$(basename "$file")" in womd-* | table2-*) bank=("${banks[@]}") ;; esac
    if [[ "$(basename "$file")" != synthetic-* && ${#bank[@]} -eq 0 ]]; then
        echo "$file: not re-verified (needs WOMD_BANK)"
        continue
    fi
    lb verify "$file" "${bank[@]}" --write || echo "$file: not verified (see above)"
done
# The cross matrix: with WOMD_BANK on its first 20 test scenes (6 generators x 6 policies, about 15 min on two
# cores), else on the synthetic bank's first 2 (named first, the other banks named so that their entries validate).
if [[ $# -ge 1 ]]; then
    lb cross --limit 20 --bank "$1"
else
    synthetic="$(python -c 'from catbench.scenario.default import synthetic_bank; print(synthetic_bank(True).bank.path)')"
    lb cross --limit 2 --bank "$synthetic"
fi
lb render "${banks[@]}"
