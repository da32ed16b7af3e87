#!/usr/bin/env bash
# What each feature a scene may leave out costs (issue 5): the same dense
# flowing state run as the baseline (A = 0, gamma_t = 0, no dump frames, no
# contact log) and with one feature switched on at a time, alternating the
# variants, median of REPS; grain-steps/s from the run's own `done:` line
# (step loop only, not the start-up) and the ratio to the baseline.
#
#   bench/features.sh [BUILD_DIR] [STEPS] [REPS] [THREADS]
#
# State: tests/data/restart/dense_pile.lmp (the demo's last frame, a 10 x 10
# cohesive slab at 24 degrees) tiled 3 x 1 (bench/tile_lammps.py): 30 x 10,
# 9900 mobile grains on 372 base grains. Scenes: bench/scenes/feature_*.toml.
# Writes bench/results/features.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
steps=${2:-3000}
reps=${3:-3}
threads=${4:-2}
load_before=$(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
/usr/bin/python3 "$root/bench/tile_lammps.py" "$root/tests/data/restart/dense_pile.lmp" "$work/dense_state.lmp" --nx 3
variants="base cohesion gamma_t dump contacts all"
for v in $variants; do
  sed "s/^steps = .*/steps = $steps/" "$root/bench/scenes/feature_$v.toml" > "$work/$v.toml"
done
"$build/plugflow" check "$work/base.toml" > "$work/check.txt"
: > "$work/rates"
for r in $(seq "$reps"); do
  for v in $variants; do
    /usr/bin/time -f '%U %S' -o "$work/cpu" "$build/plugflow" run "$work/$v.toml" -o "$work/run_$v" --overwrite --threads "$threads" > /dev/null 2>&1
    cpu=$(awk '{print $1 + $2}' "$work/cpu")
    # done: N steps in S s, R grain-steps/s, ...
    line=$(grep '^done:' "$work/run_$v/log.txt")
    secs=$(echo "$line" | awk '{print $5}')
    rate=$(echo "$line" | awk '{print $7}')
    frames=$(/usr/bin/python3 -c "import h5py; print(h5py.File('$work/run_$v/dump.h5','r',swmr=True)['particles/grains/position/step'].shape[0])")
    contacts=0
    [ -f "$work/run_$v/contacts.h5" ] && contacts=$(/usr/bin/python3 -c "import h5py; print(h5py.File('$work/run_$v/contacts.h5','r',swmr=True)['contacts/end_step'].shape[0])")
    echo "$v $r $secs $rate $frames $contacts $cpu" >> "$work/rates"
  done
done
mobile=$(awk '/^Atoms/{a=1;next} /^Velocities/{a=0} a && NF>=7 && $2==1{n++} END{print n}' "$work/dense_state.lmp")
out="$root/bench/results/features.txt"
mkdir -p "$root/bench/results"
{
  echo "# features.sh $(date -u '+%F %H:%M') UTC"
  echo "# machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/^Mem/{print $2}') GiB, $(g++ --version | head -1), commit $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- engine cli io || echo '+dirty'), load average before $load_before"
  echo "# state: dense_pile.lmp tiled 3 x 1: $mobile mobile grains, 30 x 10 box, theta 24, dt 1e-4, $steps steps, $threads threads, median of $reps (variants alternating)"
  echo "# $(grep -m1 -i 'stability' "$work/check.txt" | xargs)"
  /usr/bin/python3 - "$work/rates" <<'PY'
import sys, statistics
rows = [l.split() for l in open(sys.argv[1])]
what = {"base": "A = 0, gamma_t = 0, no dump, no contact log",
        "cohesion": "A = 0.8, ell = 0.01 (the paper's)",
        "gamma_t": "gamma_t = 10",
        "dump": "dump frame every 500 steps, observables every 100",
        "contacts": "contact log over the whole slab",
        "all": "all of the above"}
med = {}
for v in what:
    rs = [float(r[3]) for r in rows if r[0] == v]
    ss = [float(r[2]) for r in rows if r[0] == v]
    cs = [float(r[6]) for r in rows if r[0] == v]
    med[v] = (statistics.median(rs), statistics.median(ss), min(rs), max(rs),
              [r for r in rows if r[0] == v][-1][4], [r for r in rows if r[0] == v][-1][5], statistics.median(cs))
print(f"{'variant':10} {'grain-steps/s':>14} {'min..max':>21} {'loop s':>8} {'cost':>7} {'cpu s':>8} {'cpu cost':>8} {'frames':>7} {'contacts':>9}  what")
b, bc = med["base"][0], med["base"][6]
for v, (rate, secs, lo, hi, fr, co, cpu) in med.items():
    print(f"{v:10} {rate:14.4g} {lo:10.3g}..{hi:<10.3g} {secs:8.2f} {b / rate:7.3f} {cpu:8.2f} {cpu / bc:8.3f} {fr:>7} {co:>9}  {what[v]}")
print("# cost = baseline rate / variant rate (wall time of the step loop relative to the baseline; 1.10 = 10% slower)")
print("# cpu s, cpu cost: user + sys of the whole run (start-up and final checkpoint included), median, and its ratio")
print("# frames: dump frames written (1 = the frame at step 0 only); contacts: rows in contacts.h5")
PY
  echo "# load average after $(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')"
} | tee "$out"
