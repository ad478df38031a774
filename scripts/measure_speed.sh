#!/usr/bin/env bash
# The speed figures of issue 22 (docs/measured.md, "Speed of the benchmark"), on a quiet machine, each beside its
# same-run reference:  bash scripts/measure_speed.sh WOMD_BANK OUT
#   OUT/sim.json         bench sim --json (env decision steps/s and bare MuJoCo, first-reset median and p90)
#   OUT/prior.json       bench prior --json (first and later call on a scene, 1 and 2 torch threads, matmul reference)
#   OUT/eval.json        eval --json of the pretrained agent on the test split (timing: wall, per scene, reference)
#   OUT/table1/          bench generation, the six methods x three agents on the test split, --workers 2 (Table 1;
#                        its summary carries per-call and per-scene generation times, realism_s and the reference)
#   OUT/table1.wall_s    Table 1's wall time
# Takes no figure while anything else runs: check `uptime` first (load under ~0.3).
set -euo pipefail
cd "$(dirname "$0")/.."
bank="${1:?usage: measure_speed.sh WOMD_BANK OUT}"
out="${2:?usage: measure_speed.sh WOMD_BANK OUT}"
mkdir -p "$out"
uptime > "$out/uptime.txt"
python -m catbench bench sim --bank "$bank" --json > "$out/sim.json"
python -m catbench bench prior --bank "$bank" --json > "$out/prior.json"
python -m catbench eval --agent pretrained --bank "$bank" --split test --seed 0 --json --quiet > "$out/eval.json"
start=$(date +%s.%N)
python -m catbench bench generation --bank "$bank" --split test --agents replay,idm,pretrained \
    --methods raw,rule,m2i,strive,cat1,cat5 --seed 0 --workers 2 --out "$out/table1" --no-progress
echo "$(date +%s.%N) - $start" | bc > "$out/table1.wall_s"
uptime >> "$out/uptime.txt"
echo "wrote $out"
