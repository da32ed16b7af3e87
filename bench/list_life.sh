#!/usr/bin/env bash
# How long the neighbour list lives, and what that is worth (issue 5): the
# same state run with neighbour.follow_flow = true (the list is measured
# against the mean flow of its build, engine/flow_reference.hpp) and false
# (every grain within skin / 2 of its build position), alternating, median
# of PAIRS; list builds, grain-steps/s (the run's own `done:` line, step
# loop only) and the ratio. Both runs are exact: they differ only in the
# last bits (the order of each grain's pair sums follows its list).
#
#   bench/list_life.sh STATE.data [STEPS] [PAIRS] [THREADS]
#
# STATE as for bench/vs_lammps.sh (e.g. /tmp/plugflow_bench_states/chute_20000_t15.data,
# from bench/make_flowing_state.sh). STEPS default 5000, PAIRS 3, THREADS 2.
# Writes bench/results/list_life_<state>.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
state=${1:?usage: list_life.sh STATE.data [STEPS] [PAIRS] [THREADS]}
steps=${2:-5000}
pairs=${3:-3}
threads=${4:-2}
name=$(basename "$state" .data)
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$state" "$work/start.data"
plugflow_scene start.data "$steps" "$steps" > "$work/follow.toml"
sed 's/^skin = 0.1$/skin = 0.1\nfollow_flow = false/' "$work/follow.toml" > "$work/plain.toml"
grep -q '^follow_flow = false$' "$work/plain.toml"
: > "$work/rates"
for p in $(seq "$pairs"); do
  for v in follow plain; do
    (cd "$work" && "$plugflow" run "$v.toml" -o "run_$v" --overwrite --threads "$threads" > /dev/null 2>&1)
    # done: N steps in S s, R grain-steps/s, B neighbour builds, ...
    line=$(grep '^done:' "$work/run_$v/log.txt")
    echo "$v $p $(echo "$line" | awk '{print $5, $7, $9}')" >> "$work/rates"
    echo "pair $p, $v: $line" >&2
  done
done
out="$root/bench/results/list_life_$name.txt"
mkdir -p "$root/bench/results"
{
  echo "# list_life.sh"
  machine
  echo "# state: $state, $steps steps from it, $threads threads, theta 24, dt 1e-4, skin 0.1; $pairs alternating pairs, medians"
  /usr/bin/python3 - "$work/rates" <<'PY'
import sys, statistics
rows = [l.split() for l in open(sys.argv[1])]
med = {}
print("%-8s %12s %16s %14s" % ("list", "builds", "grain-steps/s", "loop s (min-max)"))
for v, what in (("follow", "follows the mean flow"), ("plain", "plain skin / 2")):
    r = [x for x in rows if x[0] == v]
    secs = [float(x[2]) for x in r]
    rate = statistics.median(float(x[3]) for x in r)
    builds = statistics.median(int(x[4]) for x in r)
    med[v] = rate
    print("%-8s %12d %16.4g %8.3f (%.3g-%.3g)   %s" % (v, builds, rate, statistics.median(secs), min(secs), max(secs), what))
print("# follow / plain = %.3f" % (med["follow"] / med["plain"]))
PY
} | tee "$out"
