#!/usr/bin/env bash
# Peak resident memory per grain: plugflow on the 125000-grain slab (and on
# the 5000-grain one, to separate the fixed part: code, libraries, OpenMP and
# HDF5 buffers) against LAMMPS (1 rank, serial; gran/hooke/history with its
# neighbour list and shear history) on the same data files and steps.
#
#   bench/memory.sh [STEPS]
#
# States from bench/make_chute_state.sh (cached in $STATES, default
# /tmp/plugflow_bench_states). STEPS default 2500: long enough for a list
# rebuild on the 125000-grain slab (its second build comes near step 2000),
# which is where a long run's peak is (the old list and its history table
# beside the new list): 300 steps, the default until session 11, saw only
# the first build (plugflow 97.6 MB there, 118.3 MB with the rebuild).
# Peak RSS from
# /usr/bin/time -v (apt-get install -y time). plugflow: 2 threads, no dump or
# contact log; its end-of-run checkpoint (a copy of the state while it is
# written) is part of its peak. B/grain over all grains (mobile and frozen);
# "marginal" = (peak at 125000 - peak at 5000) / (grains difference).
# plugflow's own census of what it holds (`memory:` at the end of a run:
# store, list, history, flow reference, kernel buffers, per grain) is
# printed under the table.
# Prints the table and writes it to bench/results/memory.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
states=${STATES:-/tmp/plugflow_bench_states}
steps=${1:-2500}
need memory.sh "$plugflow" lmp
[[ -x /usr/bin/time ]] || { echo "memory.sh: needs /usr/bin/time (apt-get install -y time)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
sizes=(5000 125000)
for n in "${sizes[@]}"; do "$root/bench/make_chute_state.sh" "$n" "$states/chute_$n.data" > /dev/null; done
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
peak_kb() { sed -n 's/.*Maximum resident set size (kbytes): //p' "$1"; }
declare -A rss grains builds census
for n in "${sizes[@]}"; do
  data="$states/chute_$n.data"
  grains[$n]=$(count_atoms "$data")
  plugflow_scene "$data" "$steps" "$steps" > "$work/scene.toml"
  OMP_NUM_THREADS=2 /usr/bin/time -v -o "$work/time_pf" "$plugflow" run "$work/scene.toml" -o "$work/pf" --overwrite --threads 2 \
    > "$work/out" 2>&1 || { cat "$work/out" >&2; exit 1; }
  rss[plugflow_$n]=$(peak_kb "$work/time_pf")
  builds[plugflow_$n]=$(grep -oP '[0-9]+(?= neighbour builds)' "$work/out" | tail -1)
  census[$n]=$(sed -n 's/^memory: //p' "$work/out" | tail -1)
  lammps_input "$data" "$steps" "$steps" > "$work/in.lmp"
  (cd "$work" && OMP_NUM_THREADS=1 /usr/bin/time -v -o time_lmp lmp -in in.lmp -log none > lmp.out 2>&1) \
    || { cat "$work/lmp.out" >&2; exit 1; }
  rss[lammps_$n]=$(peak_kb "$work/time_lmp")
  builds[lammps_$n]=$(awk '/^Neighbor list builds/ {print $NF}' "$work/lmp.out" | tail -1)
  echo "$n grains: plugflow ${rss[plugflow_$n]} kB, LAMMPS ${rss[lammps_$n]} kB" >&2
done
mkdir -p "$root/bench/results"
out="$root/bench/results/memory.txt"
{
  machine
  echo "# peak RSS (/usr/bin/time -v), $steps steps from bench/make_chute_state.sh states, A = 0; plugflow 2 threads, LAMMPS 1 rank (OMP_NUM_THREADS=1)"
  printf "%-9s %8s %12s %10s %18s %12s\n" code grains "peak MB" "B/grain" "marginal B/grain" "list builds"
  a=${sizes[0]} b=${sizes[1]}
  for code in plugflow lammps; do
    for n in "${sizes[@]}"; do
      marginal="-"
      [[ $n == "$b" ]] && marginal=$(printf "%.0f" "$(calc "1024 * (${rss[${code}_$b]} - ${rss[${code}_$a]}) / (${grains[$b]} - ${grains[$a]})")")
      printf "%-9s %8d %12.1f %10.0f %18s %12s\n" "$code" "${grains[$n]}" "$(calc "${rss[${code}_$n]} / 1024")" \
        "$(calc "1024 * ${rss[${code}_$n]} / ${grains[$n]}")" "$marginal" "${builds[${code}_$n]:-?}"
    done
  done
  echo "# goal: plugflow under 400 B/grain on the 125000-grain slab"
  for n in "${sizes[@]}"; do echo "# plugflow's census at the end of the ${grains[$n]}-grain run (MB = MiB): ${census[$n]}"; done
} | tee "$out"
