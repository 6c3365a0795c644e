#!/usr/bin/env bash
# settle-box side by side: segcal (CPU, one process) and LIGGGHTS 3.8 (one process), at the
# same time on two cores of this machine, as ../shared/design/benchmarks.md asks; prints both
# psps and the ratio segcal / LIGGGHTS.
#
#   bash bench/liggghts_ratio.sh [N] [STEPS]          (defaults 27000 5000)
#
# Needs `liggghts` (Debian: apt-get install -y liggghts) and the peers' case in
# ../shared/peers/ (settle-box.in, make_init.py), or PEERS=/path/to/peers.
# PYTHON (default: the project's .venv) runs segcal from this checkout (PYTHONPATH is set to it,
# so the worktree's dem/ is measured, not an installed one). CORES="0 1" pins the two processes
# to those cores with taskset (default: no pinning; on a machine shared with other jobs, pinning
# can leave one of them on a busy core). LIGGGHTS is run again and again while segcal runs, so that
# both cores stay busy all the time; its figure is the median of the runs that ended while
# segcal was running. Work files go to WORK (default: a temporary directory). On a machine shared
# with other jobs it also prints a CPU-time ratio: each code's particle-steps per second of the CPU
# time it got (segcal: process time of the measured loop; LIGGGHTS: its loop time times its CPU
# share, from /usr/bin/time), which time-sharing with other jobs disturbs less than wall time.
# segcal runs with single spheres' orientations off (settle_box.py --sphere-orientation off), as
# LIGGGHTS' nve/sphere tracks no orientation; SPHERE_ORIENTATION=on integrates them (the engine's
# default). The BENCH line says which (sphere_orientation=on|off).
set -euo pipefail

N=${1:-27000}
STEPS=${2:-5000}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PEERS=${PEERS:-$ROOT/../shared/peers}
[ -d "$PEERS" ] || PEERS=/work/shared/peers
PYTHON=${PYTHON:-$ROOT/.venv/bin/python}
[ -x "$PYTHON" ] || PYTHON=/work/main/.venv/bin/python
ORIENT=${SPHERE_ORIENTATION:-off}
PIN_A=() PIN_B=()
if [ -n "${CORES:-}" ]; then
    read -r CORE_A CORE_B <<< "$CORES"
    PIN_A=(taskset -c "$CORE_A") PIN_B=(taskset -c "$CORE_B")
fi
WORK=${WORK:-$(mktemp -d)}
command -v liggghts > /dev/null || { echo "liggghts not found (apt-get install -y liggghts)" >&2; exit 1; }

cd "$WORK"
python3 "$PEERS/make_init.py" "$N" init.data > /dev/null
# compile segcal's kernels first (a short run), so that the timed run starts at once
PYTHONPATH=$ROOT "$PYTHON" "$ROOT/bench/settle_box.py" --device cpu --n 1000 --steps 40 --sphere-orientation "$ORIENT" \
    > /dev/null

PYTHONPATH=$ROOT "${PIN_A[@]}" "$PYTHON" "$ROOT/bench/settle_box.py" --device cpu --n "$N" --steps "$STEPS" \
    --sphere-orientation "$ORIENT" \
    > segcal.txt 2> segcal.err &
SEG=$!
runs=0
: > liggghts_loops.txt
: > liggghts_cpu.txt
while kill -0 "$SEG" 2> /dev/null; do
    runs=$((runs + 1))
    /usr/bin/time -f "%e %U %S" -o "liggghts_$runs.time" "${PIN_B[@]}" liggghts -var datafile init.data \
        -var steps "$STEPS" -in "$PEERS/settle-box.in" -log "liggghts_$runs.log" -echo none > "liggghts_$runs.out" 2>&1
    if kill -0 "$SEG" 2> /dev/null; then  # ended while segcal still ran: a side-by-side figure
        grep "^Loop time" "liggghts_$runs.log" | awk '{print $4}' >> liggghts_loops.txt
        # the loop's CPU time: its wall time times the process's CPU share (user + sys over elapsed)
        loop=$(grep "^Loop time" "liggghts_$runs.log" | awk '{print $4}')
        awk -v loop="$loop" '{print loop * ($2 + $3) / $1}' "liggghts_$runs.time" >> liggghts_cpu.txt
    fi
done
wait "$SEG"
BENCH=$(grep '^BENCH' segcal.txt)
echo "$BENCH"
SEG_PSPS=$(sed -n 's/.* psps=\([^ ]*\).*/\1/p' <<< "$BENCH")
if [ ! -s liggghts_loops.txt ]; then
    # segcal finished first: the first LIGGGHTS run overlapped it for most of its time
    grep "^Loop time" liggghts_1.log | awk '{print $4}' >> liggghts_loops.txt
    loop=$(grep "^Loop time" liggghts_1.log | awk '{print $4}')
    awk -v loop="$loop" '{print loop * ($2 + $3) / $1}' liggghts_1.time >> liggghts_cpu.txt
fi
SEG_CPU_PSPS=$(sed -n 's/.* cpu_psps=\([^ ]*\).*/\1/p' <<< "$BENCH")
awk '$1 == "Step" {f=1; next} /^Loop time/{f=0} f && NF == 7 {last=$0} END{split(last, c);
     printf "LIGGGHTS step %s: ke %s J (translation) + %s J (rotation), contacts per particle %s\n", c[1], c[3], c[4], c[6]}' \
    liggghts_1.log
python3 - "$N" "$STEPS" "$SEG_PSPS" liggghts_loops.txt "$SEG_CPU_PSPS" liggghts_cpu.txt <<'EOF'
import statistics, sys
n, steps, seg = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
loops = [float(x) for x in open(sys.argv[4]).read().split()]
lig = [n * steps / t for t in loops]
med = statistics.median(lig)
print(f"LIGGGHTS psps={med:.3g} (median of {len(lig)} side-by-side runs: {', '.join(f'{p:.3g}' for p in lig)})")
print(f"RATIO segcal/LIGGGHTS = {seg / med:.3f}  (segcal psps={seg:.3g}, N={n}, steps={steps})")
if sys.argv[5]:  # per CPU second: what each process did while it ran (a shared machine)
    lig_cpu = statistics.median([n * steps / t for t in open(sys.argv[6]).read().split() for t in [float(t)]])
    seg_cpu = float(sys.argv[5])
    print(f"CPU-TIME RATIO segcal/LIGGGHTS = {seg_cpu / lig_cpu:.3f}  (psps per CPU second: segcal {seg_cpu:.3g}, "
          f"LIGGGHTS {lig_cpu:.3g})")
EOF
echo "load average after the runs: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "work files: $WORK"
