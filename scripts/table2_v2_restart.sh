#!/usr/bin/env bash
# Restart the Table-2 v2 sweep (issue 28) on any machine, in the background, from the one commit its runs come from.
#
#   bash scripts/table2_v2_restart.sh WOMD_SOURCE      e.g. ../shared/data/womd_cat500/raw_scenes_500.tar.xz
#
# The frozen commit is the one the committed runs' records name. Its tree predates those records, so this script
# copies them (and sweep.json) from this checkout into the sweep folder, where `table2_sweep.sh run-v2` skips every
# finished run and trains the others (resuming from checkpoints left on this machine). Progress:
# ${CATBENCH_CACHE:-~/.cache/catbench}/sweeps/table2_v2/progress.log; then `table2_sweep.sh collect-v2` from here.
set -euo pipefail
src="$(realpath -e "${1:?usage: table2_v2_restart.sh WOMD_SOURCE}")"   # absolute: the sweep runs from the worktree
cd "$(dirname "$0")/.."
cache="${CATBENCH_CACHE:-$HOME/.cache/catbench}"
results=leaderboard/results/table2_v2
sha="$(python -c 'import json,sys; print(json.load(open(sys.argv[1]))["metadata"]["git_sha"])' "$results"/runs/replay-s0/done.json)"
tree="$cache/worktree-v2"
[[ -d "$tree" ]] || git worktree add --detach "$tree" "$sha"
[[ "$(git -C "$tree" rev-parse HEAD)" == "$sha" ]] || { echo "$tree: not at $sha" >&2; exit 2; }
out="$cache/sweeps/table2_v2"
mkdir -p "$out/runs"
[[ -f "$out/sweep.json" ]] || cp "$results/sweep.json" "$out/sweep.json"
for record in "$results"/runs/*/; do
    name="$(basename "$record")"
    [[ -f "$out/runs/$name/done.json" ]] || { rm -rf "$out/runs/$name"; cp -r "$record" "$out/runs/$name"; }
done
cd "$tree"
nohup setsid bash scripts/table2_sweep.sh run-v2 "$src" > "$cache/v2.log" 2>&1 &
echo "table2 v2 sweep: started from $sha in $tree (pid $!); progress in $out/progress.log"
