#!/usr/bin/env bash
# plugflow against LAMMPS (pair_style gran/hooke/history, the same law at
# A = 0) on the same chute state, side by side: grain-steps per second with 1
# and 2 threads / MPI ranks, alternating runs, median of PAIRS pairs, the
# ratio plugflow / LAMMPS (of the medians, best against best, and pair by
# pair), and the final kinetic energies of both.
#
#   bench/vs_lammps.sh STATE [STEPS] [PAIRS]
#
# STATE is a LAMMPS data file (atom_style sphere, frozen grains type 2), e.g.
# from bench/make_chute_state.sh 42000 /tmp/plugflow_bench_states/chute_42000.data,
# or a plugflow run directory, whose newest checkpoint is exported with
# `plugflow export-lammps`. STEPS default 20000, PAIRS default 3.
# ANGLE=24 (degrees), THERMO=N (a thermo row every N steps in both codes;
# default STEPS / 10) and PLUGFLOW=path/to/plugflow in the environment.
#
# The law of both codes: from a run directory, its scene's (scene.toml:
# contact kn, kt, gamma_n, gamma_t, mu; run.dt; neighbour.skin; gravity g
# and angle_deg; a scene with cohesion, A != 0, is refused with exit status
# 2: LAMMPS has no such law); from a data file, the paper's: kn 2e5, kt 2/7
# kn, gamma_n 50, gamma_t 0, mu 0.5, dt 1e-4, skin 0.1, g 1, 24 degrees.
# KN, KT, GAMMA_N, GAMMA_T, MU, DT, SKIN, G and ANGLE in the environment
# override either (GAMMA_T=25: both damped). plugflow's list skin follows
# its lists' life from SKIN (neighbour.skin_auto, its default; LAMMPS keeps
# SKIN, and the table says where plugflow's ended); SKIN_AUTO=false fixes
# it at SKIN as well. LAMMPS: dampflag 0 when
# gamma_t = 0, else 1; neighbor SKIN bin, rebuilt when needed, checked every
# step; frozen type 2 (fix freeze; no base-base pairs), nve/sphere, gravity
# G along (sin, 0, -cos), newton on, comm_modify vel yes; plugflow writes no
# dump frames, checkpoints or contact log. LAMMPS with 2 ranks: processors
# 2 1 1 (the box split in x, both ranks get work), OMP_NUM_THREADS=1, and
# Open MPI's default wait (ranks poll while they wait, as plugflow's OpenMP
# threads spin by default; with mpi_yield_when_idle 1 LAMMPS's 2-rank loop
# was 2% slower, session 11).
# grain-steps/s counts mobile grains over the time loop (plugflow's "done:
# N steps in T s", the stepping loop without the step-0 output and the
# end-of-run checkpoint; LAMMPS's "Loop time", without its setup); the wall
# time of the whole process (reading the file, setup, the checkpoint) is
# given beside it. KE = translational + rotational of
# the mobile grains at the last step.
# Prints the table and writes it to bench/results/vs_lammps_<state>.txt with
# the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
state=${1:?usage: vs_lammps.sh STATE.data|RUN_DIR [STEPS] [PAIRS]}
need vs_lammps.sh "$plugflow" lmp mpirun
steps=${2:-20000}
pairs=${3:-3}
thermo=${THERMO:-$(( steps / 10 > 0 ? steps / 10 : 1 ))}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
load_state vs_lammps.sh "$state" "$work"
law_defaults
angle=${ANGLE:-${SCENE_ANGLE:-24}}
[[ "$(calc "$GAMMA_T != 0")" == 1 ]] && name+="_gamma_t${GAMMA_T}"
[[ -n "${THERMO:-}" ]] && name+="_thermo${THERMO}"
lammps_input start.data "$steps" "$thermo" "$angle" > "$work/in_1.lmp"
lammps_input start.data "$steps" "$thermo" "$angle" "processors 2 1 1" > "$work/in_2.lmp"
plugflow_scene start.data "$steps" "$thermo" "$angle" > "$work/scene.toml"
total=$(count_atoms "$work/start.data")
mobile=$(count_atoms "$work/start.data" 1)
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
now() { date +%s.%N; }
declare -A wall loop
ke_pf=() ke_lmp=()
# The 1-thread / 1-rank runs of both codes on the same CPU (PIN_CPU, default
# the last; PIN_CPU=none: wherever the system puts them): the two vCPUs of
# the shared machines here run the kernel at different speeds (session 16:
# 2.9 s on cpu0 against 2.3 s on cpu1 for the same run, for LAMMPS 4.1 against
# 3.1 to 3.8 s), so an unpinned 1-thread ratio says which CPU each landed on.
pin_cpu=${PIN_CPU:-$(( $(nproc) - 1 ))}
pinned() {  # pinned THREADS COMMAND...: the command, on pin_cpu if THREADS is 1
  if [[ $1 == 1 && $pin_cpu != none ]] && command -v taskset > /dev/null; then shift; taskset -c "$pin_cpu" "$@"
  else shift; "$@"; fi
}
mpi_bind() { [[ $1 == 1 && $pin_cpu != none ]] && echo "--bind-to none"; }  # (else Open MPI binds the rank itself)
for p in $(seq "$pairs"); do
  for threads in 1 2; do
    t0=$(now)
    OMP_NUM_THREADS=$threads pinned "$threads" "$plugflow" run "$work/scene.toml" -o "$work/pf" --overwrite --threads "$threads" > "$work/pf.out" 2>&1 \
      || { cat "$work/pf.out" >&2; exit 1; }
    t1=$(now)
    wall[plugflow_$threads]+=" $(calc "$t1 - $t0")"
    loop[plugflow_$threads]+=" $(loop_seconds "$work/pf")"
    pf_skin=$(sed -n 's/^done: .*; list skin \([^ ]*\) .*/\1/p' "$work/pf/log.txt")
    pf_skin=${pf_skin:-$SKIN}
    # The last observables row (at step STEPS) in full precision.
    ke_pf[$threads]=$(/usr/bin/python3 -c "
import h5py
o = h5py.File('$work/pf/dump.h5', 'r')['observables']
assert o['kinetic_translational']['step'][-1] == $steps
print('%.10g' % (o['kinetic_translational']['value'][-1] + o['kinetic_rotational']['value'][-1]))")
    t0=$(now)
    # shellcheck disable=SC2046
    (cd "$work" && OMP_NUM_THREADS=1 pinned "$threads" mpirun --allow-run-as-root $(mpi_bind "$threads") -np "$threads" lmp -in "in_$threads.lmp" -log none > lmp.out 2>&1) \
      || { cat "$work/lmp.out" >&2; exit 1; }
    t1=$(now)
    wall[lammps_$threads]+=" $(calc "$t1 - $t0")"
    loop[lammps_$threads]+=" $(awk '/^Loop time of/ {print $4}' "$work/lmp.out" | tail -1)"
    ke_lmp[$threads]=$(awk -v s="$steps" '$1 == s && NF == 3 {printf "%.10g", $2 + $3}' "$work/lmp.out" | tail -1)
    echo "pair $p, $threads thread(s)/rank(s): plugflow loop $(echo "${loop[plugflow_$threads]}" | awk '{print $NF}') s, lammps $(echo "${loop[lammps_$threads]}" | awk '{print $NF}') s" >&2
  done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR]=$1} END{print (NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2}'; }
fastest() { tr ' ' '\n' | grep -v '^$' | sort -g | head -1; }
spread() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR]=$1} END{printf "%.3g-%.3g", a[1], a[NR]}'; }
out="$root/bench/results/vs_lammps_$name.txt"
mkdir -p "$root/bench/results"
{
  machine
  echo "# 1 thread / 1 rank pinned to cpu $pin_cpu (PIN_CPU)"
  echo "# LAMMPS $(lmp -h | sed -n 's/.*Simulator - //p' | head -1), $(mpirun --version 2>&1 | head -1)"
  echo "# state: $state ($total grains, $mobile mobile), $steps steps from it, theta = $angle, A = 0, kn = $KN, kt = $KT, gamma_n = $GAMMA_N, gamma_t = $GAMMA_T, mu = $MU, dt = $DT, skin $SKIN, g = $G"
  echo "# list skin: LAMMPS $SKIN throughout; plugflow from $SKIN, neighbour.skin_auto = $SKIN_AUTO, at the end $pf_skin"
  echo "# alternating runs (plugflow 1, lammps 1, plugflow 2, lammps 2) x $pairs; medians; grain-steps/s = mobile grains x steps / loop time"
  printf "%-9s %7s %10s %14s %10s %14s %10s\n" code threads "loop s" "(min-max)" "wall s" "grain-steps/s" "ns/g-step"
  declare -A rate_of
  for threads in 1 2; do for code in plugflow lammps; do
    m=$(echo "${loop[${code}_$threads]}" | median)
    w=$(echo "${wall[${code}_$threads]}" | median)
    rate_of[${code}_$threads]=$(calc "$mobile * $steps / $m")
    printf "%-9s %7d %10.3f %14s %10.3f %14.4g %10.1f\n" "$code" "$threads" "$m" "($(echo "${loop[${code}_$threads]}" | spread))" "$w" \
      "${rate_of[${code}_$threads]}" "$(calc "1e9 * $m / ($mobile * $steps)")"
  done; done
  for threads in 1 2; do
    ratio=$(calc "${rate_of[plugflow_$threads]} / ${rate_of[lammps_$threads]}")
    dke=$(calc "200 * (${ke_pf[$threads]} - ${ke_lmp[$threads]}) / (${ke_pf[$threads]} + ${ke_lmp[$threads]})")
    # Best against best as well: the other tenants only ever slow a run,
    # so each code's fastest loop is the least disturbed.
    best=$(calc "$(echo "${loop[lammps_$threads]}" | fastest) / $(echo "${loop[plugflow_$threads]}" | fastest)")
    # And pair by pair: each pair's two runs are back to back, so their
    # ratio sees the same phase of the machine's load.
    by_pair=$(paste <(tr ' ' '\n' <<< "${loop[lammps_$threads]}" | grep -v '^$') \
      <(tr ' ' '\n' <<< "${loop[plugflow_$threads]}" | grep -v '^$') | awk '{printf "%.6g ", $1 / $2}')
    printf "# %d thread(s)/rank(s): plugflow / LAMMPS = %.3f (best / best %.3f; pair by pair %.3f, %s)  | final KE plugflow %s, LAMMPS %s (%+.2f%%)\n" \
      "$threads" "$ratio" "$best" "$(echo "$by_pair" | median)" "$(echo "$by_pair" | spread)" \
      "${ke_pf[$threads]}" "${ke_lmp[$threads]}" "$dke"
  done
  # How far round-off has grown by the last step: LAMMPS's 1-rank and
  # 2-rank runs sum their forces in different orders, so their final KEs
  # differ by chaos alone; a gap to plugflow no larger than that is no
  # difference in the physics. plugflow's must be the same (its runs are
  # bitwise equal on 1 and 2 threads; compared here at the 10 digits printed).
  [[ ${ke_pf[1]} == "${ke_pf[2]}" ]] && pf_same="the same" || pf_same="DIFFERENT"
  printf "# final KE, 1 against 2 threads/ranks: plugflow %s; LAMMPS %+.2f%% (its two runs differ by round-off grown chaotically: the yardstick for the KE gaps above)\n" \
    "$pf_same" "$(calc "200 * (${ke_lmp[2]} - ${ke_lmp[1]}) / (${ke_lmp[2]} + ${ke_lmp[1]})")"
  printf "# 2 vs 1 thread(s): plugflow %.2fx, LAMMPS %.2fx\n" "$(calc "${rate_of[plugflow_2]} / ${rate_of[plugflow_1]}")" \
    "$(calc "${rate_of[lammps_2]} / ${rate_of[lammps_1]}")"
} | tee "$out"
