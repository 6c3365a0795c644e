#!/usr/bin/env bash
# Run on the GPU machine (see ../shared/gpu/README.md) with warp installed in /tmp/site:
#   bash bench/gpu_run.sh smoke|bench|rigs|tests|late|env|profile|ab|regs|pt|times|prec|all
# smoke: small cases, captured and eager; bench: settle-box N=1e6 (float64, float32, 128-thread blocks), 8e6 and batched worlds; rigs: bench/rigs.py at paper scale;
# tests: the whole suite, the cuda-parametrised tests and the rest in two parallel processes.
# Logs go to $OUT (or /tmp/out): gpu_card.txt, gpu_bench.log, gpu_rigs.log, gpu_tests_*.log.
# Compiled kernels are kept in /tmp/warpcache (only /tmp survives between calls on a warm machine);
# a carried .wcache/ (bench/aot_cuda.py) seeds it.
# Limits and sizes through the environment: STEPS, STEPS8, STEPSW, WORLDS, T1, T32, T8, TW, TR, RIGS,
# RIG_CAP, RIG_BATCH (e.g. 1,64: batch sizes of bench/rigs.py), TT, TS, PYTEST_ARGS; B128=0 skips the 128-thread-block line. Runs are captured graphs
# (the default launch policy); the --eager lines are the same cases stepped from Python.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warpcache}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT" "$WARP_CACHE_PATH"
# Kernels compiled here ahead of time (bench/aot_cuda.py --out .wcache), when carried.
[ -d .wcache ] && cp -rn .wcache/. "$WARP_CACHE_PATH/"
what=${1:-all}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu_card.txt"
# smoke: a small box captured and eager, and a small batch, before anything long (each a few seconds)
if [ "$what" = smoke ] || [ "$what" = all ]; then
  {
    timeout ${TS:-60} python3 bench/settle_box.py --device cuda:0 --n 1000 --steps 2000
    timeout ${TS:-60} python3 bench/settle_box.py --device cuda:0 --n 1000 --steps 500 --eager
    timeout ${TS:-60} python3 bench/settle_box.py --device cuda:0 --n 1000 --worlds 4 --steps 1000 --vary-friction
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_smoke.log"
fi
if [ "$what" = bench ] || [ "$what" = all ]; then
  {
    one=$(timeout ${T1:-140} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-5000} 2>&1)
    echo "$one"
    SEGCAL_DEM_PRECISION=float32 timeout ${T32:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-5000}
    if [ "${B128:-1}" = 1 ]; then
      timeout ${T32:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-5000} --block-dim 128
    fi
    # N=8e6: as many of the 5000 steps as fit in T8 (less ~60 s of set-up) at the N=1e6 speed.
    psps=$(echo "$one" | grep -o 'psps=[0-9.e+]*' | tail -n1 | sed 's/psps=//')
    steps8=${STEPS8:-$(python3 -c "print(max(500, min(5000, int(float('${psps:-1e8}') * (${T8:-160} - 60) / 8e6 / 100) * 100)))")}
    timeout ${T8:-160} python3 bench/settle_box.py --device cuda:0 --n 8000000 --steps $steps8
    # per-step host time: small models, captured (the default) against eager stepping
    for n in 1 1000; do
      timeout ${TS:-60} python3 bench/settle_box.py --device cuda:0 --n $n --steps 20000
      timeout ${TS:-60} python3 bench/settle_box.py --device cuda:0 --n $n --steps 5000 --eager
    done
    timeout ${T32:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps 1000 --eager
    for w in ${WORLDS:-1 16 128 512}; do
      timeout $((${TW:-30} + w / 10)) python3 bench/settle_box.py --device cuda:0 --n 8000 --worlds $w --steps ${STEPSW:-2000} --vary-friction
    done
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_bench.log"
fi
# "late" (tests and rigs in one call): the tests that run on the CPU start in the background
# while the cuda tests run on the GPU; the rigs follow, alone on the GPU, so that their
# timings are not shared with the tests.
if [ "$what" = tests ] || [ "$what" = all ] || [ "$what" = late ]; then
  timeout ${TT:-480} python3 -m pytest -q -p no:cacheprovider tests -k "not cuda" ${PYTEST_ARGS:-} \
    > "$OUT/gpu_tests_cpu.log" 2>&1 &
  timeout ${TT:-480} python3 -m pytest -q -p no:cacheprovider tests -k cuda --durations=10 ${PYTEST_ARGS:-} \
    > "$OUT/gpu_tests_cuda.log" 2>&1
  wait
  tail -n 14 "$OUT/gpu_tests_cpu.log" "$OUT/gpu_tests_cuda.log"
fi
# profile: per-kernel tables (eager, each launch synchronised) of the loose 1e6 box and of a filled
# 64-world paper-scale ledge (captured to 1.0 simulated s, then one host wake's steps profiled)
if [ "$what" = profile ]; then
  {
    timeout ${TP:-90} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPSP:-1500} --profile
    timeout ${TR:-240} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch ${RIG_BATCH:-64} --profile-after ${AFTER:-1.0}
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_profile.log"
fi
# ab: a kernel change measured in one call: the cost of a graph node by kind (bench/graph_nodes.py),
# the 1e6 box (pair threads PAIR_THREADS, e.g. "slot owner"; sphere orientation off), float32, the one-sphere floor, 512 worlds, the paper-scale ledge (1 world to the end, 64 worlds profiled
# after AFTER simulated s), then the cuda-parametrised tests
if [ "$what" = ab ]; then
  {
    timeout ${TS:-60} python3 bench/graph_nodes.py --device cuda:0
    for t in ${PAIR_THREADS:-slot}; do
      timeout ${T1:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-3000} --pair-threads $t
    done
    timeout ${T1:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-3000} --sphere-orientation off
    SEGCAL_DEM_PRECISION=float32 timeout ${T32:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-3000}
    timeout ${TS:-30} python3 bench/settle_box.py --device cuda:0 --n 1 --steps 20000
    timeout ${TW:-60} python3 bench/settle_box.py --device cuda:0 --n 8000 --worlds 512 --steps ${STEPSW:-2000} --vary-friction
    timeout ${TR:-90} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch 1
    timeout ${TP:-150} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch ${RIG_BATCH:-64} --profile-after ${AFTER:-1.0}
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_ab.log"
  timeout ${TT:-200} python3 -m pytest -q -p no:cacheprovider tests -k cuda ${PYTEST_ARGS:-} > "$OUT/gpu_tests_cuda.log" 2>&1
  tail -n 12 "$OUT/gpu_tests_cuda.log"
fi
# regs: register caps per kernel measured in one call (dem.launch.max_registers): for each of VARIANTS
# (";"-separated values of SEGCAL_DEM_MAX_REGISTERS, "none" = no cap) the 1e6 box, the paper-scale
# ledge of one world to the end and the 64-world ledge profiled after AFTER simulated s
if [ "$what" = regs ]; then
  IFS=';' read -ra variants <<< "${VARIANTS:-none}"
  {
    for v in "${variants[@]}"; do
      echo "== SEGCAL_DEM_MAX_REGISTERS=$v"
      export SEGCAL_DEM_MAX_REGISTERS="$v"
      timeout ${T1:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-3000}
      timeout ${TR:-90} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch 1
      timeout ${TP:-150} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch ${RIG_BATCH:-64} --profile-after ${AFTER:-1.0}
    done
    unset SEGCAL_DEM_MAX_REGISTERS
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_regs.log"
fi
# pt: the pair kernels' thread layouts (dem.launch.PAIR_THREADS) measured in one call, each of PAIR_THREADS
# (default "slot gather") through SEGCAL_DEM_PAIR_THREADS: the 1e6 box, 512 worlds, the paper-scale ledge
# of 64 worlds and of one to their ends; then the cuda-parametrised tests
if [ "$what" = pt ]; then
  {
    for t in ${PAIR_THREADS:-slot gather}; do
      echo "== SEGCAL_DEM_PAIR_THREADS=$t"
      export SEGCAL_DEM_PAIR_THREADS=$t
      timeout ${T1:-60} python3 bench/settle_box.py --device cuda:0 --n 1000000 --steps ${STEPS:-3000}
      timeout ${TW:-60} python3 bench/settle_box.py --device cuda:0 --n 8000 --worlds 512 --steps ${STEPSW:-2000} --vary-friction
      for k in ${RIG_BATCH:-64 1}; do
        timeout ${TR:-130} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch $k
      done
    done
    unset SEGCAL_DEM_PAIR_THREADS
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_pt.log"
  timeout ${TT:-150} python3 -m pytest -q -p no:cacheprovider tests -k cuda ${PYTEST_ARGS:-} > "$OUT/gpu_tests_cuda.log" 2>&1
  tail -n 12 "$OUT/gpu_tests_cuda.log"
fi
# times: device time per kernel (bench/rigs.py --device-times-after) of the paper-scale ledge, one world and
# RIG_BATCH worlds (default 64), at AFTER simulated s (default 2.5: the drain), for each of PAIR_THREADS
if [ "$what" = times ]; then
  {
    for t in ${PAIR_THREADS:-slot}; do
      for k in 1 ${RIG_BATCH:-64}; do
        SEGCAL_DEM_PAIR_THREADS=$t timeout ${TP:-150} python3 bench/rigs.py --device cuda:0 --rigs ledge --batch $k \
          --device-times-after ${AFTER:-2.5} | sed "s/^device times/[pair_threads=$t] device times/"
      done
    done
  } 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_times.log"
fi
# prec: bench/precision.py at paper scale (PREC_WORLDS worlds of RIGS, default ledge,bin: the KPIs of
# float32 against float64's replicate spread, and each batch's wall time); float32's speed: the pt mode
# with SEGCAL_DEM_PRECISION=float32
if [ "$what" = prec ]; then
  timeout ${TR:-500} python3 bench/precision.py --device cuda:0 --coarse 1 --worlds ${PREC_WORLDS:-16} --rigs ${RIGS:-ledge,bin} \
    2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_prec.log"
fi
# env: the machine's Python packages, and the screenshot-measuring rig tests with their files kept in $OUT/pt
if [ "$what" = env ]; then
  python3 -c "import sys, numpy, scipy, cv2, skimage, h5py, click; print(sys.version.split()[0], 'numpy', numpy.__version__, 'scipy', scipy.__version__, 'cv2', cv2.__version__, 'skimage', skimage.__version__, 'h5py', h5py.__version__, 'click', click.__version__)" 2>&1 | tee "$OUT/gpu_env.txt"
  timeout ${TE:-120} python3 -m pytest -q -p no:cacheprovider tests/calibrate/test_rig_runs.py -k "cli_rig_render or bin_heap_forms" \
    --basetemp="$OUT/pt" --tb=short > "$OUT/gpu_env_tests.log" 2>&1
  tail -n 5 "$OUT/gpu_env_tests.log"
fi
if [ "$what" = rigs ] || [ "$what" = all ] || [ "$what" = late ]; then
  for r in ${RIGS:-ledge bin bulk_density bin_mixture}; do
    timeout ${TR:-140} python3 bench/rigs.py -v --device cuda:0 --rigs $r ${RIG_CAP:+--cap $RIG_CAP} ${RIG_BATCH:+--batch $RIG_BATCH}
  done 2>&1 | grep --line-buffered -v "Warp CUDA warning" | tee -a "$OUT/gpu_rigs.log"
fi
