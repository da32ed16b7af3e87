#!/usr/bin/env bash
# Where a step's time goes, block by block (issue 5): the same state run on
# 1 and on 2 threads with PLUGFLOW_BLOCK_TIMES set, which makes the force
# kernel time each block of 256 grains (store order) and note the thread
# that ran it (engine/force_loop.hpp, BlockTimes). Prints, per block, the
# microseconds per step on 1 and on 2 threads, the thread and the share of
# steps it ran as a steal; then, per thread, the sum of its blocks and the
# excess of its slow blocks (time above 1.2 times the thread's median
# block, where the two shares meet: bench/README.md, session 23).
#
#   bench/block_times.sh STATE.data|RUN_DIR [STEPS]
#
# STATE as for bench/vs_lammps.sh (a run directory's law and tilt come from
# its scene.toml). STEPS default 5000. Writes
# bench/results/block_times_<state>.txt with the machine, whose "core to
# core" line says whether the two vCPUs shared a die (about 60 ns) or not
# (about 230 ns): the excess follows it.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
state=${1:?usage: block_times.sh STATE.data|RUN_DIR [STEPS]}
steps=${2:-5000}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
load_state block_times.sh "$state" "$work" > /dev/null
law_defaults
angle=${ANGLE:-${SCENE_ANGLE:-24}}
plugflow_scene start.data "$steps" "$steps" "$angle" > "$work/scene.toml"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
for threads in 1 2; do
  if ! (cd "$work" && PLUGFLOW_BLOCK_TIMES=1 "$plugflow" run scene.toml -o "run_$threads" --overwrite \
    --threads "$threads" > "$work/out_$threads" 2>&1); then
    echo "block_times.sh: the run on $threads thread(s) failed:" >&2
    tail -5 "$work/out_$threads" >&2
    exit 1
  fi
  grep -q '^# block times' "$work/run_$threads/log.txt" ||
    { echo "block_times.sh: $plugflow wrote no block times (a build before PLUGFLOW_BLOCK_TIMES?)" >&2; exit 1; }
  sed -n '/^# block times/,$p' "$work/run_$threads/log.txt" | grep -E '^[0-9]' > "$work/blocks_$threads"
  grep '^done:' "$work/run_$threads/log.txt" | sed "s/^/# $threads thread(s): /" >> "$work/done"
done
out="$root/bench/results/block_times_$name.txt"
mkdir -p "$root/bench/results"
{
  echo "# block_times.sh"
  machine
  echo "# state: $state, $steps steps from it, theta $angle, dt $DT, skin $SKIN; blocks of 256 grains in store order"
  cat "$work/done"
  /usr/bin/python3 - "$work/blocks_1" "$work/blocks_2" <<'PY'
import statistics, sys
one = [l.split() for l in open(sys.argv[1])]
two = [l.split() for l in open(sys.argv[2])]
print("%6s %12s %12s %7s %9s %10s" % ("block", "us 1 thread", "us 2 threads", "thread", "stolen %", "2 / 1"))
for a, b in zip(one, two):
    u1, u2 = float(a[1]), float(b[1])
    print("%6s %12.2f %12.2f %7s %9s %10.2f" % (a[0], u1, u2, b[2], b[3], u2 / u1 if u1 > 0 else 0.0))
print("# 1 thread: blocks sum to %.1f us per step" % sum(float(a[1]) for a in one))
for t in sorted({b[2] for b in two}):
    mine = [float(b[1]) for b in two if b[2] == t]
    med = statistics.median(mine)
    excess = sum(u - med for u in mine if u > 1.2 * med)
    print("# 2 threads, thread %s: %d blocks, sum %.1f us per step, median block %.2f us, slow blocks' excess %.1f us"
          % (t, len(mine), sum(mine), med, excess))
PY
} | tee "$out"
