#!/usr/bin/env bash
# Do the pinned kernels make the rows independent of the kernel families a CPU picks? (docs/measured.md, "Pinned
# kernels"). Runs a Table 1 (LIMIT test scenes, every method and agent) and a 2-seed `eval` of the pretrained agent
# four times: pinned and native, each under this machine's own kernel choices ("epyc": OpenBLAS Haswell, as this
# workplace's AMD machines force) and under an AVX-512 Intel machine's ("xeon": OpenBLAS SkylakeX, ATen AVX-512,
# numpy's every dispatch, MKL's AUTO branch), then counts the rows that differ between the two (timing columns
# aside).
#
#   bash scripts/kernel_check.sh WOMD_BANK OUT [LIMIT]     (LIMIT default 50; resumable: finished parts are kept)
set -euo pipefail
cd "$(dirname "$0")/.."
bank="${1:?usage: kernel_check.sh WOMD_BANK OUT [LIMIT]}"
out="${2:?usage: kernel_check.sh WOMD_BANK OUT [LIMIT]}"
limit="${3:-50}"
clean=(env -u NPY_DISABLE_CPU_FEATURES -u OPENBLAS_CORETYPE -u OPENBLAS_NUM_THREADS -u OPENBLAS_L2_SIZE -u MKL_CBWR
       -u MKL_NUM_THREADS -u OMP_NUM_THREADS -u ATEN_CPU_CAPABILITY -u DNNL_MAX_CPU_ISA -u CATBENCH_KERNELS)
declare -A outer=(
    [epyc]="OPENBLAS_CORETYPE=Haswell"
    [xeon]="OPENBLAS_CORETYPE=SkylakeX ATEN_CPU_CAPABILITY=avx512 MKL_CBWR=AUTO MKL_ENABLE_INSTRUCTIONS=AVX512"
)
for mode in pinned native; do
    for cpu in epyc xeon; do
        dir="$out/$mode-$cpu"
        # shellcheck disable=SC2086  # the outer assignments are words on purpose
        run=("${clean[@]}" ${outer[$cpu]} CATBENCH_KERNELS="$mode" python -m catbench)
        echo "== $mode, $cpu-like kernel choices" >&2
        "${run[@]}" bench generation --bank "$bank" --split test --agents replay,idm,pretrained \
            --methods raw,rule,m2i,strive,cat1,cat5 --seed 0 --limit "$limit" --workers 2 --out "$dir/table1" >/dev/null
        for seed in 0 1; do
            [[ -f "$dir/eval-s$seed/summary.json" ]] ||
                "${run[@]}" eval --agent pretrained --bank "$bank" --split test --seed "$seed" --limit "$limit" \
                    --out "$dir/eval-s$seed" --quiet >/dev/null
        done
    done
done
python - "$out" <<'PY'
import sys
from pathlib import Path

import pandas as pd

out = Path(sys.argv[1])
timing = ["gen_time_s", "gen_cpu_s"]
for mode in ("pinned", "native"):
    for part in ("table1", "eval-s0", "eval-s1"):
        a, b = (pd.read_csv(out / f"{mode}-{cpu}" / part / "episodes.csv", dtype=str, keep_default_na=False)
                for cpu in ("epyc", "xeon"))
        a, b = (t.drop(columns=[c for c in timing if c in t]) for t in (a, b))
        differ = int((a != b).any(axis=1).sum()) if a.shape == b.shape else -1
        print(f"{mode:6s} {part:8s} rows {len(a):5d}  differing between epyc- and xeon-like kernels: {differ}")
PY
