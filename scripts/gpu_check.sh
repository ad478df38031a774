#!/usr/bin/env bash
# The GPU check of issue 22, for a machine with an NVIDIA GPU (never needed by CI): under 5 minutes.
#
#   bash scripts/gpu_check.sh [OUT]      (OUT defaults to $OUT, else /tmp/catbench-gpu-check)
#
# 1. the lean TD3 update at the paper's settings on the GPU and, in the same run, on the CPU
#    (`bench train-speed --pipelines replay --workers 1`, 2000 steps after a 500-step warm-up; the env stays on
#    the CPU either way), each as JSON with its own bare-env and matmul references;
# 2. one CAT episode rendered offscreen with EGL on the GPU (synthetic bank, cat5 against the pretrained agent).
# Needs torch with CUDA in the environment (the CPU build cannot see a GPU; `--device cuda` then exits 2 saying so).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-/tmp/catbench-gpu-check}}"
mkdir -p "$out"
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || echo "nvidia-smi: not found"; } > "$out/gpu.txt"
python -c "import torch; print(torch.__version__, torch.version.cuda, torch.cuda.is_available())" > "$out/torch.txt"
speed=(bench train-speed --pipelines replay --steps 2000 --warmup 500 --workers 1 --seed 0)
timeout 180 python -m catbench "${speed[@]}" --device cuda --out "$out/train_speed_cuda.json"
timeout 150 python -m catbench "${speed[@]}" --device cpu --out "$out/train_speed_cpu.json"
scene="$(python -c "from catbench.scenario.default import resolve_bank; print(resolve_bank(None, quiet=True).bank.ids('test')[0])")"
MUJOCO_GL=egl timeout 120 python -m catbench render --scenario "$scene" --agent pretrained --generator cat5 \
    --out "$out/cat5_egl.mp4" --no-progress
echo "wrote $out"
