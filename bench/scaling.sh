#!/usr/bin/env bash
# Cost per grain-step against the number of grains, plugflow alone, with 2
# threads and 1 thread: the neighbour search and the force loop are O(N), so
# ns per grain-step should stay flat (within 20% of the smallest N's).
#
#   bench/scaling.sh [GRAIN_STEPS] [REPS] [wide|cut]
#
# States (bench/make_chute_state.sh, cached in $STATES, default
# /tmp/plugflow_bench_states). wide (default): the same H = 100 slab at every
# N, the box scaled (5224 grains in 10 x 5, 20896 in 20 x 10, 41792 in
# 20 x 20, 125376 in 40 x 30), so each grain sees the same flow. cut: the
# paper's 40 x 10 box with the pile taller (5000, 20000, 41792 grains: H
# about 10, 43, 92) and 125000 in 40 x 30: a thin slab flows slower and
# rebuilds its neighbour list less often, so cost per grain-step also
# changes with H, not only with N.
# Each run takes GRAIN_STEPS / N steps from the state (default 1.5e8 mobile
# grain-steps, so every size does the same work), A = 0, theta 24, no dump,
# checkpoint or contact log, a thermo row every THERMO steps (default 1000,
# the same for every size: rows every tenth of a run put one every 50 steps
# on the largest, each a plain step there, and cost it 10%; session 30);
# REPS runs per size and thread count (default
# 3), interleaved; median and min-max of ns per mobile grain-step over the
# time loop (plugflow's "done: N steps in T s": the stepping loop, without the step-0
# output and the end-of-run checkpoint, as LAMMPS's "Loop time" leaves out its setup).
# Prints the table and writes it to bench/results/scaling_<shape>.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
states=${STATES:-/tmp/plugflow_bench_states}
grain_steps=${1:-1.5e8}
thermo=${THERMO:-1000}
reps=${2:-3}
shape=${3:-wide}
sizes=(5000 20000 42000 125000)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
prefix=$([[ $shape == cut ]] && echo chute || echo wide)
for n in "${sizes[@]}"; do "$root/bench/make_chute_state.sh" "$n" "$states/${prefix}_$n.data" "$shape" > /dev/null; done
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
declare -A ns mobile_of total_of steps_of
for n in "${sizes[@]}"; do
  data="$states/${prefix}_$n.data"
  total_of[$n]=$(count_atoms "$data")
  mobile_of[$n]=$(count_atoms "$data" 1)
  steps_of[$n]=$(awk -v g="$grain_steps" -v m="${mobile_of[$n]}" 'BEGIN{s = int(g / m / 100 + 0.5) * 100; print (s < 100 ? 100 : s)}')
  plugflow_scene "$data" "${steps_of[$n]}" "$thermo" > "$work/scene_$n.toml"
done
for r in $(seq "$reps"); do
  for n in "${sizes[@]}"; do
    for threads in 2 1; do
      OMP_NUM_THREADS=$threads "$plugflow" run "$work/scene_$n.toml" -o "$work/run" --overwrite --threads "$threads" > "$work/out" 2>&1 \
        || { cat "$work/out" >&2; exit 1; }
      s=${steps_of[$n]}
      t=$(loop_seconds "$work/run")
      v=$(calc "1e9 * $t / ($s * ${mobile_of[$n]})")
      ns[${n}_$threads]+=" $v"
      printf "rep %d, %6d grains, %d thread(s): %.1f ns/grain-step\n" "$r" "$n" "$threads" "$v" >&2
    done
  done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR]=$1} END{print (NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2}'; }
lo() { tr ' ' '\n' | grep -v '^$' | sort -g | head -1; }
hi() { tr ' ' '\n' | grep -v '^$' | sort -g | tail -1; }
mkdir -p "$root/bench/results"
out="$root/bench/results/scaling_$shape.txt"
{
  machine
  echo "# plugflow alone, A = 0, theta 24, dt 1e-4, skin 0.1, from bench/make_chute_state.sh states; $grain_steps mobile grain-steps per run, a thermo row every $thermo steps, $reps runs each, interleaved"
  if [[ $shape == wide ]]; then echo "# wide: the same H = 100 slab at every N, boxes 10 x 5, 20 x 10, 20 x 20, 40 x 30"
  else echo "# cut: 40 x 10 box, pile cut to H about 10, 43, 92; 125000 in 40 x 30 (H 92)"; fi
  printf "%8s %8s %7s %8s %12s %16s %12s %10s\n" grains mobile steps threads "ns/g-step" "(min-max)" "g-steps/s" "vs first"
  for threads in 2 1; do
    first=""
    verdict="flat within 20%"
    for n in "${sizes[@]}"; do
      m=$(echo "${ns[${n}_$threads]}" | median)
      [[ -z $first ]] && first=$m
      rel=$(calc "$m / $first")
      if [[ $(calc "($rel > 1.2 || $rel < 0.8) ? 1 : 0") == 1 ]]; then verdict="NOT flat within 20%"; fi
      printf "%8d %8d %7d %8d %12.1f %16s %12.4g %10.3f\n" "${total_of[$n]}" "${mobile_of[$n]}" "${steps_of[$n]}" "$threads" "$m" \
        "($(printf '%.1f-%.1f' "$(echo "${ns[${n}_$threads]}" | lo)" "$(echo "${ns[${n}_$threads]}" | hi)"))" "$(calc "1e9 / $m")" "$rel"
    done
    echo "# $threads thread(s): cost per grain-step $verdict of the ${sizes[0]}-grain value"
    costs=$(for n in "${sizes[@]}"; do echo "${ns[${n}_$threads]}" | median; done | tr '\n' ' ')
    mid=$(echo "$costs" | median) most=$(echo "$costs" | hi) least=$(echo "$costs" | lo)
    printf "# %d thread(s): largest / smallest cost %.2f; every size within %.0f%% of the median over the sizes (%.1f ns)\n" "$threads" \
      "$(calc "$most / $least")" "$(calc "100 * (($most - $mid > $mid - $least) ? $most - $mid : $mid - $least) / $mid")" "$mid"
  done
  for n in "${sizes[@]}"; do
    printf "# %6d grains: speed-up 2 threads / 1 thread %.2fx\n" "$n" "$(calc "$(echo "${ns[${n}_1]}" | median) / $(echo "${ns[${n}_2]}" | median)")"
  done
} | tee "$out"
