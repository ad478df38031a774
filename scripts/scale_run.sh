#!/usr/bin/env bash
# The 5,000-scene scale run (docs/scale.md): a synthetic sharded bank, `bench generation --methods raw,cat1
# --agents replay,idm` through a local Ray instance, the driver's RSS, the first 100 scenes against the local
# executor. Resumable: rerun it and finished steps are skipped. Output outside the work tree:
#   bash scripts/scale_run.sh [OUT]        (default ~/.cache/catbench/scale; N=5000 WORKERS=2 override)
# The timed steps pause the background training sweep (~/.cache/catbench/sweep_pause.sh, where it exists) and always
# resume it (trap): 500 scenes, then all N when the 500's wall time x N/500 (or $EST_TIMED, seconds) is at most
# 45 min; else all N run under load, resuming the 500 (RSS and identity; the timing figure is then the 500's).
# STOP_AFTER_ESTIMATE=1 stops after the estimate.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # scripts/scale_run.py imports this checkout's catbench
OUT=${1:-$HOME/.cache/catbench/scale}
N=${N:-5000}
WORKERS=${WORKERS:-2}
PAUSE=$HOME/.cache/catbench/sweep_pause.sh
mkdir -p "$OUT"
log() { echo "$(date '+%F %T') $*" | tee -a "$OUT/log.txt"; }
resume_sweep() { [[ -x $PAUSE ]] && "$PAUSE" cont >/dev/null || true; }
trap resume_sweep EXIT INT TERM
machine() { echo "{\"uptime\": \"$(uptime)\", \"cpu\": \"$(lscpu | grep 'Model name' | sed 's/.*: *//')\"}"; }

BANK=$OUT/bank-$N
if [[ ! -f $BANK/manifest.json ]]; then
  log "synth $N scenes (sharded, Ray, $WORKERS workers)"
  /usr/bin/time -f '%e s wall' python -m catbench scenarios synth --out "$BANK" --n "$N" --seed 0 --test-fraction 0 \
    --format sharded --executor ray --workers "$WORKERS" 2>&1 | tee -a "$OUT/log.txt"
fi
python - "$BANK" <<'PY' | tee "$OUT/bank_open.json"
import json, sys, time
t = time.perf_counter()
from catbench.scenario.bank import Bank
b = Bank(sys.argv[1]); n = len(b.ids())
print(json.dumps({"n_scenarios": n, "open_s": time.perf_counter() - t, "sha256": b.sha256}))
PY

[[ -f $OUT/estimate/driver.json ]] || { log "estimate: 50 scenes, Ray, unpaused"; machine > "$OUT/estimate.machine.json"
  python scripts/scale_run.py generate "$OUT/estimate" "$BANK" --limit 50 --workers "$WORKERS" | tee -a "$OUT/log.txt"; }
[[ -f $OUT/local-100/driver.json ]] || { log "local executor, first 100 scenes"
  python scripts/scale_run.py generate "$OUT/local-100" "$BANK" --limit 100 --executor local \
    --workers "$WORKERS" | tee -a "$OUT/log.txt"; }

EST=$(python -c "import json; r = json.load(open('$OUT/estimate/driver.json')); print(int(r['wall_s'] * $N / 50))")
log "estimated wall for $N scenes (from 50, unpaused, with the one-off realism pass over the train split): $EST s"
[[ ${STOP_AFTER_ESTIMATE:-0} == 1 ]] && exit 0
timed() {  # timed LIMIT: a Ray run of the first LIMIT scenes (all: N) with the sweep paused, the machine recorded
  local name=ray-$1
  [[ -f $OUT/$name/driver.json ]] && return 0
  "$PAUSE" stop >/dev/null 2>&1 && log "sweep paused" || true
  machine > "$OUT/$name.machine-start.json"
  python scripts/scale_run.py generate "$OUT/$name" "$BANK" --limit "$1" --workers "$WORKERS" | tee -a "$OUT/log.txt"
  machine > "$OUT/$name.machine-end.json"
  resume_sweep && log "sweep resumed"
}
timed 500  # a few minutes paused; its wall time (the one-off realism pass of the 50-scene run is cached) estimates N
EST=$(python -c "import json; print(int(json.load(open('$OUT/ray-500/driver.json'))['wall_s'] * $N / 500))")
log "estimated wall for $N scenes (from the paused 500): $EST s"
if (( ${EST_TIMED:-$EST} <= 2700 )); then
  timed "$N"
else  # too long to pause the sweep for: all N (resuming the 500) under load; the timing figure is the 500's
  if [[ ! -f $OUT/ray-$N/driver.json ]]; then
    [[ -d $OUT/ray-$N ]] || cp -r "$OUT/ray-500" "$OUT/ray-$N"
    rm -f "$OUT/ray-$N/driver.json"
    log "all $N scenes under load (the sweep running), resuming the first 500"
    machine > "$OUT/ray-$N.machine-start.json"
    python scripts/scale_run.py generate "$OUT/ray-$N" "$BANK" --workers "$WORKERS" | tee -a "$OUT/log.txt"
    machine > "$OUT/ray-$N.machine-end.json"
  fi
fi
python scripts/scale_run.py compare "$OUT/local-100" "$OUT/ray-$N" 100 | tee "$OUT/identity.json" || true
python - "$OUT" "$N" <<'PY' | tee "$OUT/summary.json"
import json, sys
from pathlib import Path
out, n = Path(sys.argv[1]), sys.argv[2]
read = lambda name: json.loads((out / name).read_text())
runs = {k: {"driver": read(f"ray-{k}/driver.json"), "machine_start": read(f"ray-{k}.machine-start.json"),
            "machine_end": read(f"ray-{k}.machine-end.json")} for k in ("500", n)}
print(json.dumps({"bank_open": read("bank_open.json"), "estimate_50": read("estimate/driver.json"),
                  "runs": runs, "first_100_identical": read("identity.json")}, indent=1))
PY
pid=$(pgrep -f spawn_main | head -1 || true)
[[ -z $pid ]] || log "sweep state: $(ps -o stat= -p "$pid")"
