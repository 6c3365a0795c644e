#!/usr/bin/env bash
# Run on the GPU machine (see ../shared/gpu/README.md) with warp installed in /tmp/site:
#   bash bench/gpu_run.sh tests|bench|all
# Logs go to $OUT (or /tmp/out): gpu_card.txt, gpu_bench.log, gpu_tests.log.
# Limits and sizes through the environment: STEPS, STEPS8, STEPSW, WORLDS, T1, T8, TW, TT, PYTEST_ARGS.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
what=${1:-all}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu_card.txt"
if [ "$what" = bench ] || [ "$what" = all ]; then
  {
    timeout ${T1:-150} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-5000}
    timeout ${T8:-150} python3 bench/settle_box.py --device cuda:0 --n 8000000 --steps ${STEPS8:-2000}
    for w in ${WORLDS:-1 16 128 512}; do
      timeout ${TW:-60} python3 bench/settle_box.py --device cuda:0 --n 8000 --worlds $w --steps ${STEPSW:-2000} --vary-friction
    done
  } 2>&1 | grep -v "Warp CUDA warning" | tee "$OUT/gpu_bench.log"
fi
if [ "$what" = tests ] || [ "$what" = all ]; then
  timeout ${TT:-240} python3 -m pytest -q -p no:cacheprovider tests ${PYTEST_ARGS:-} 2>&1 | tee "$OUT/gpu_tests.log" | tail -25
fi
