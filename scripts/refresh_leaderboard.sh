#!/usr/bin/env bash
# Re-record the project's own leaderboard entries from a clean checkout, in the pinned kernels (every command below
# produces a result, so `python -m catbench` pins them: catbench.kernels), re-verify every entry in full and
# re-render the board.
# Usage: bash scripts/refresh_leaderboard.sh [WOMD_BANK]   (runs land under ${CATBENCH_CACHE:-~/.cache/catbench}/lb)
# Without WOMD_BANK only the synthetic-bank entries are re-recorded; with it the WOMD Table-1 entries (a Table 1 on
# the 98 test scenes), the shipped agents' entries (womd-pretrained, womd-closed_loop: eval seeds 0 and 1) and the
# Table-2 entries' seeds whose actor-only policy files are committed (the other seeds keep their recorded rows and
# stay self-reported: nothing can re-run them).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ -n "$(git status --porcelain -- catbench assets)" ]]; then
    echo "refresh_leaderboard.sh: catbench/ or assets/ has uncommitted changes; run it from a clean checkout" >&2
    exit 2
fi
runs="${CATBENCH_CACHE:-$HOME/.cache/catbench}/lb"
rm -rf "$runs" && mkdir -p "$runs"
methods=raw,rule,m2i,strive,cat1,cat5
lb() { python -m catbench leaderboard "$@"; }
evals() {  # evals NAME AGENT_OR_POLICY_ARGS... : eval seeds 0 and 1 into $runs/NAME-s0, -s1 and submit them
    local name="$1"; shift
    for seed in 0 1; do python -m catbench eval "$@" --split test --seed "$seed" --out "$runs/$name-s$seed" --quiet; done
    lb submit --results "$runs/$name-s0" --results "$runs/$name-s1" --name "$name" --force --no-rerun "${banks[@]}"
}

banks=()
# Synthetic bank (the default bank): generators, and the reference agents as policies.
python -m catbench bench generation --split test --agents replay,idm,pretrained --methods "$methods" --seed 0 \
    --workers 2 --out "$runs/synthetic-gen"
lb submit --results "$runs/synthetic-gen" --name 'synthetic-{method}' --force --no-rerun
for agent in replay idm pretrained closed_loop; do evals "synthetic-$agent" --agent "$agent"; done
if [[ $# -ge 1 ]]; then
    banks=(--bank "$1")  # the synthetic (default) bank is always checked too
    python -m catbench bench generation --bank "$1" --split test --agents replay,idm,pretrained --methods "$methods" \
        --seed 0 --workers 2 --out "$runs/womd-gen"
    lb submit --results "$runs/womd-gen" --name 'womd-{method}' --force --no-rerun "${banks[@]}"
    for agent in pretrained closed_loop; do evals "womd-$agent" --agent "$agent" --bank "$1"; done
    # Table 2 (five seeds): a folder per run as the sweep lays it out, re-evaluated where its actor is committed.
    table="leaderboard/results/table2"
    mkdir -p "$runs/table2/runs" && cp "$table/sweep.json" "$runs/table2/"
    for run in "$table"/runs/*/; do
        name="$(basename "$run")" && seed="${name##*-s}" && mine="$runs/table2/runs/$name"
        mkdir -p "$mine" && cp "$run/done.json" "$mine/"
        if [[ -f "$run/actor.zip" ]]; then
            python -m catbench eval --policy "${run}actor.zip" --bank "$1" --split test --seed "$seed" \
                --out "$mine/eval" --quiet
        else
            cp -r "$run/eval" "$mine/eval"
        fi
    done
    lb submit --results "$runs/table2" --name 'table2-{pipeline}' --force --no-rerun "${banks[@]}"
fi
# The project's re-run of every entry (generators and every policy seed in full): the statuses the board shows.
lb reverify --full --workers 2 --write "${banks[@]}"
# The cross matrix (CROSS=0 keeps the committed one): with WOMD_BANK on its first 20 test scenes (6 generators x 6
# policies, about 15 min on two cores), else on the synthetic bank's first 2 (named first, the other banks named so
# that their entries validate).
if [[ "${CROSS:-1}" == 0 ]]; then
    :
elif [[ $# -ge 1 ]]; then
    lb cross --limit 20 --bank "$1"
else
    synthetic="$(python -c 'from catbench.scenario.default import synthetic_bank; print(synthetic_bank(True).bank.path)')"
    lb cross --limit 2 --bank "$synthetic"
fi
lb render "${banks[@]}"
