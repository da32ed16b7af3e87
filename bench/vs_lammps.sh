#!/usr/bin/env bash
# plugflow against LAMMPS (gran/hooke/history, the same law at A = 0) on the
# same chute state, side by side: grain-steps per second with 1 and 2
# threads / MPI ranks, alternating runs, and the final kinetic energies.
#
#   bench/vs_lammps.sh RUN_DIR [STEPS] [ANGLE_DEG] [PAIRS]
#
# RUN_DIR is a finished plugflow run (e.g. out/demo after tools/quickstart);
# its last frame is the starting state of both codes. Results are printed
# and written to bench/results/vs_lammps_<name>.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
run=$(cd "$1" && pwd)
steps=${2:-20000}
angle=${3:-24}
pairs=${4:-3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
/usr/bin/python3 "$root/bench/dump_to_lammps.py" "$run/dump.h5" "$work/start.data"
sin=$(/usr/bin/python3 -c "import math; print(repr(math.sin(math.radians($angle))))")
cos=$(/usr/bin/python3 -c "import math; print(repr(math.cos(math.radians($angle))))")
cat > "$work/in.lmp" <<LMP
units lj
atom_style sphere
dimension 3
boundary p p f
comm_modify vel yes
newton off
processors * 1 1
read_data start.data
neighbor 0.1 bin
neigh_modify delay 0 every 1 check yes exclude type 2 2
pair_style gran/hooke/history 200000 NULL 50 NULL 0.5 0
pair_coeff * *
group mobile type 1
group base type 2
fix 1 mobile nve/sphere
fix 2 base freeze
fix 3 mobile gravity 1.0 vector $sin 0 -$cos
timestep 1e-4
compute ke mobile ke
compute rke mobile erotate/sphere
thermo_style custom step c_ke c_rke
thermo_modify norm no
thermo $steps
run $steps
LMP
cat > "$work/scene.toml" <<TOML
[initial]
lammps_data = "start.data"
frozen_types = [2]
[gravity]
angle_deg = $angle
[run]
steps = $steps
[output]
dump_every = 0
thermo_every = $steps
TOML
mobile=$(awk '/^Atoms/{a=1;next} /^Velocities/{a=0} a && NF>=7 && $2==1{n++} END{print n}' "$work/start.data")
time_cmd() { local t0 t1; t0=$(date +%s.%N); "$@" > "$work/last.log" 2>&1; t1=$(date +%s.%N); echo "$t1 - $t0" | bc -l; }
declare -A times
for p in $(seq "$pairs"); do
  for threads in 1 2; do
    times[plugflow_$threads]+=" $(OMP_NUM_THREADS=$threads time_cmd "$root/build/plugflow" run "$work/scene.toml" -o "$work/pf" --overwrite)"
    ke_pf=$(/usr/bin/python3 -c "import h5py; f=h5py.File('$work/pf/dump.h5','r',swmr=True); o=f['observables']; print(o['kinetic_translational/value'][-1]+o['kinetic_rotational/value'][-1])")
    times[lammps_$threads]+=" $(cd "$work" && time_cmd mpirun --allow-run-as-root -np $threads lmp -in in.lmp -log none)"
    ke_lmp=$(awk -v s=$steps '$1==s && NF==3 {print $2+$3}' "$work/last.log" | tail -1)
  done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR]=$1} END{print (NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2}'; }
out="$root/bench/results/vs_lammps_$(basename "$run").txt"
mkdir -p "$root/bench/results"
{
  echo "# plugflow vs LAMMPS $(date -u +%F) on $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores"
  echo "# state: last frame of $run ($mobile mobile grains), $steps steps, theta = $angle, A = 0, dt = 1e-4, skin 0.1"
  printf "%-10s %8s %14s %14s %8s\n" code threads "median s" "grain-steps/s" runs
  for code in plugflow lammps; do for threads in 1 2; do
    m=$(echo "${times[${code}_$threads]}" | median)
    printf "%-10s %8d %14.3f %14.4g %8d\n" $code $threads "$m" "$(echo "$mobile * $steps / $m" | bc -l)" "$pairs"
  done; done
  echo "# final KE (translational + rotational): plugflow $ke_pf ; lammps $ke_lmp"
} | tee "$out"
