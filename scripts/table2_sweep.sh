#!/usr/bin/env bash
# The committed Table-2 sweeps, continued across machines and sessions.
#
#   bash scripts/table2_sweep.sh run WOMD_BANK [OUT]        Table 2: 4 pipelines x seeds 0-4, --protocol cpu (150k)
#   bash scripts/table2_sweep.sh run-long WOMD_BANK [OUT]   the longer runs: replay, closed_loop x seeds 0-1, cpu-long
#   bash scripts/table2_sweep.sh run-release WOMD_BANK [OUT]   the release's training loop (--loop release):
#                                                           replay, closed_loop x seeds 0-2, --protocol cpu (150k)
#   bash scripts/table2_sweep.sh run-v2 WOMD_BANK [OUT]     the headline Table 2 (issue 28): --protocol cpu-v2,
#                                                           replay + closed_loop x seeds 0-11, then rule + open_loop
#                                                           x seeds 0-5, two runs at once, a seed pair at a time
#   bash scripts/table2_sweep.sh collect[-long|-release|-v2] WOMD_BANK [OUT]   commit-ready results of the runs finished
#
# run-v2 refuses to start from a modified checkout: every v2 run comes from one commit (its record names the sha).
# Run it from a detached worktree of that commit, e.g.
#   git worktree add --detach ~/.cache/catbench/worktree-v2 <sha> && cd ~/.cache/catbench/worktree-v2 &&
#   nohup bash scripts/table2_sweep.sh run-v2 BANK > ~/.cache/catbench/v2.log 2>&1 &
# (on a new machine `bash scripts/table2_v2_restart.sh WOMD_SOURCE` does all of that, the committed records included)
# and watch it with `tail -f ~/.cache/catbench/sweeps/table2_v2/progress.log`; collect-v2 from the main checkout
# copies each finished run (record, every evaluation's rows, actor.zip, actor.json) into leaderboard/results/table2_v2.
#
# run trains the runs not finished yet (resumable; hours). OUT (default ${CATBENCH_CACHE:-~/.cache/catbench}/
# sweeps/table2, .../table2_long or .../table2_release) is the working folder, outside the work tree. A finished run's record (done.json:
# metadata and every evaluation's summary; evals/: every evaluation's episodes; eval/: its final evaluation) is all
# the sweep needs of it, so `run` first copies the committed records of leaderboard/results/<table>/runs/ into OUT:
# on a new machine only the unfinished runs train. `collect` writes summary.json, table.md and curves.png of the
# finished runs (`bench training --report`) and copies them and the finished runs' records (no weights, no
# checkpoints) into leaderboard/results/<table>/.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: table2_sweep.sh run|collect|run-long|collect-long|run-release|collect-release|run-v2|collect-v2 WOMD_BANK [OUT]"
mode="${1:?$usage}"
bank="${2:?$usage}"
loop=paper
against=()
case "$mode" in
*-long) table=table2_long; pipelines=replay,closed_loop; seeds="${SEEDS:-0,1}"; protocol=cpu-long ;;
*-release) table=table2_release; pipelines=replay,closed_loop; seeds="${SEEDS:-0,1,2}"; protocol=cpu; loop=release
    against=(--baseline leaderboard/results/table2) ;;   # read against the committed paper-loop runs
*-v2) table=table2_v2; pipelines=replay,rule,open_loop,closed_loop; seeds="${SEEDS:-0,1,2,3,4,5,6,7,8,9,10,11}"
    protocol=cpu-v2 ;;
*) table=table2; pipelines=replay,rule,open_loop,closed_loop; seeds="${SEEDS:-0,1,2,3,4}"; protocol=cpu ;;
esac
out="${3:-${CATBENCH_CACHE:-$HOME/.cache/catbench}/sweeps/$table}"
results="leaderboard/results/$table"
sweep=(bench training --pipelines "$pipelines" --protocol "$protocol" --bank "$bank" --out "$out" --loop "$loop" "${against[@]}")

if [[ "$mode" == run-v2 ]] && ! git diff --quiet HEAD; then
    echo "run-v2: the checkout has uncommitted changes; run it from a clean detached worktree of one commit" >&2
    exit 2
fi
case "$mode" in
run | run-long | run-release | run-v2)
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
    if [[ "$mode" == run-v2 ]]; then
        # The primary contrast's pair of each seed first (replay + closed_loop, seeds 0-11), then the secondary
        # pipelines' (rule + open_loop, seeds 0-5); each pair trains side by side. --pipelines is one sweep's
        # subset, so the manifest (sweep.json) is the same for every call.
        for seed in ${seeds//,/ }; do
            python -m catbench "${sweep[@]}" --pipelines replay,closed_loop --seeds "$seed" --workers 2
        done
        secondary="${SECONDARY_SEEDS:-0,1,2,3,4,5}"
        for seed in ${secondary//,/ }; do
            python -m catbench "${sweep[@]}" --pipelines rule,open_loop --seeds "$seed" --workers 2
        done
        exit 0
    fi
    # One seed at a time, so that every pipeline's run of a seed trains side by side (and finishes) before the next.
    for seed in ${seeds//,/ }; do
        python -m catbench "${sweep[@]}" --seeds "$seed" --workers 2
    done
    python -m catbench "${sweep[@]}" --seeds "$seeds" --workers 2   # all finished: the whole sweep's report
    ;;
collect | collect-long | collect-release | collect-v2)
    python -m catbench "${sweep[@]}" --seeds "$seeds" --report
    mkdir -p "$results/runs"
    cp "$out/sweep.json" "$out/summary.json" "$out/table.md" "$out/curves.png" "$results/"
    for run in "$out"/runs/*/; do
        name="$(basename "$run")"
        [[ -f "$run/done.json" && -f "$run/eval/summary.json" ]] || continue
        mkdir -p "$results/runs/$name/eval"
        cp "$run/done.json" "$results/runs/$name/"
        cp "$run/eval/summary.json" "$run/eval/episodes.csv" "$results/runs/$name/eval/"
        if [[ -d "$run/evals" ]]; then
            mkdir -p "$results/runs/$name/evals"
            cp "$run"/evals/*.csv.gz "$results/runs/$name/evals/"
        fi
        for small in actor.zip actor.json; do   # the actor-only policy (v2 runs write it when they finish)
            [[ -f "$run/$small" ]] && cp "$run/$small" "$results/runs/$name/"
        done
    done
    ;;
*)
    echo "$usage" >&2
    exit 2
    ;;
esac
