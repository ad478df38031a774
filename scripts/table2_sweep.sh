#!/usr/bin/env bash
# The committed Table-2 sweep (4 pipelines x 3 seeds, --protocol cpu), continued across machines and sessions.
#
#   bash scripts/table2_sweep.sh run WOMD_BANK [OUT]      train the runs not finished yet (resumable; hours)
#   bash scripts/table2_sweep.sh collect WOMD_BANK [OUT]  commit-ready results of the runs finished so far
#
# OUT (default ${CATBENCH_CACHE:-~/.cache/catbench}/sweeps/table2) is the working folder, outside the work tree. A
# finished run's record (done.json: metadata and every evaluation; eval/: its final evaluation) is all the sweep
# needs of it, so `run` first copies the committed records of leaderboard/results/table2/runs/ into OUT: on a new
# machine only the unfinished runs train. `collect` writes summary.json, table.md and curves.png of the finished
# runs (`bench training --report`) and copies them and the finished runs' records (no weights, no checkpoints)
# into leaderboard/results/table2/.
set -euo pipefail
cd "$(dirname "$0")/.."
mode="${1:?usage: table2_sweep.sh run|collect WOMD_BANK [OUT]}"
bank="${2:?usage: table2_sweep.sh run|collect WOMD_BANK [OUT]}"
out="${3:-${CATBENCH_CACHE:-$HOME/.cache/catbench}/sweeps/table2}"
results=leaderboard/results/table2
sweep=(bench training --pipelines replay,rule,open_loop,closed_loop --seeds 0,1,2 --protocol cpu --bank "$bank"
       --out "$out")

case "$mode" in
run)
    mkdir -p "$out/runs"
    [[ -f "$out/sweep.json" || ! -f "$results/sweep.json" ]] || cp "$results/sweep.json" "$out/sweep.json"
    for record in "$results"/runs/*/; do
        [[ -d "$record" ]] || continue
        name="$(basename "$record")"
        if [[ ! -f "$out/runs/$name/done.json" ]]; then
            rm -rf "$out/runs/$name"
            cp -r "$record" "$out/runs/$name"
            echo "$name: finished earlier (committed record)"
        fi
    done
    python -m catbench "${sweep[@]}" --workers 2
    ;;
collect)
    python -m catbench "${sweep[@]}" --report
    mkdir -p "$results/runs"
    cp "$out/sweep.json" "$out/summary.json" "$out/table.md" "$out/curves.png" "$results/"
    for run in "$out"/runs/*/; do
        name="$(basename "$run")"
        [[ -f "$run/done.json" && -f "$run/eval/summary.json" ]] || continue
        mkdir -p "$results/runs/$name/eval"
        cp "$run/done.json" "$results/runs/$name/"
        cp "$run/eval/summary.json" "$run/eval/episodes.csv" "$results/runs/$name/eval/"
    done
    ;;
*)
    echo "usage: table2_sweep.sh run|collect WOMD_BANK [OUT]" >&2
    exit 2
    ;;
esac
