# Shared by the bench scripts (source it): the machine description, the
# plugflow scene and LAMMPS input that run the same chute from a LAMMPS data
# file with the same physics (SPEC 3 at A = 0: LAMMPS gran/hooke/history),
# and small helpers. Expects $root and $plugflow to be set by the caller.
#
# The scripts leave OpenMP's own wait policy (threads spin briefly, then
# sleep), as a user gets it. On a machine shared with other work export
# OMP_WAIT_POLICY=PASSIVE (spinning threads that share a core with another
# process run several times slower); machine() writes the policy into the
# results.

# The cache line's trip between the two CPUs (build/bench/core_to_core), if
# built: the hypervisor places the vCPUs differently from hour to hour, and
# a 2-thread run's speed-up follows it (bench/README.md, session 16).
core_to_core() {
  local tool
  tool="$(dirname "${plugflow:-$root/build/plugflow}")/bench/core_to_core"
  if [[ -x $tool ]]; then "$tool" 2>/dev/null | sed -n 's/^core to core: \([0-9]* ns\).*/\1/p' || true; fi
}
c2c_before=$(core_to_core)

machine() {  # the machine, as '#' lines: where and when these numbers were measured
  echo "# $(date -u '+%F %H:%M UTC') on $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores ($(lscpu | sed -n 's/^Thread(s) per core: *//p') thread(s)/core), $(awk '/MemTotal/ {printf "%.1f GB", $2 / 1048576}' /proc/meminfo)"
  echo "# $(g++ --version | head -1); source tree $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- engine cli io 2>/dev/null || echo ' with local changes'); binary $plugflow: $("$plugflow" --version 2>/dev/null | head -1)"
  echo "# load average before: $load_before; after: $(cut -d' ' -f1-3 /proc/loadavg); OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-unset (OpenMP default)}"
  [[ -n $c2c_before ]] && echo "# core to core (build/bench/core_to_core, one way): before ${c2c_before}, after $(core_to_core)"
  return 0
}

calc() { awk "BEGIN { print $* }"; }  # arithmetic that takes 1e9 and 1.2e+03

# count_atoms DATA [TYPE]: atoms in a LAMMPS data file (of TYPE only, if given)
count_atoms() {
  awk -v t="${2:-}" '/^Atoms/{a=1;next} /^Velocities/{a=0} a && NF>=7 && (t == "" || $2 == t) {n++} END{print n}' "$1"
}

# plugflow_scene DATA STEPS THERMO [ANGLE]: a plugflow scene that runs the
# state in DATA (type 2 frozen) for STEPS steps with nothing written but the
# log and an observables row every THERMO steps.
plugflow_scene() {
  cat <<TOML
[initial]
lammps_data = "$1"
frozen_types = [2]
[gravity]
angle_deg = ${4:-24.0}
g = 1.0
[contact]
kn = 200000.0
kt = 57142.857142857145
gamma_n = 50.0
gamma_t = ${GAMMA_T:-0.0}
mu = 0.5
[cohesion]
A = 0.0
[neighbour]
skin = 0.1
[run]
dt = 1e-4
steps = $2
[output]
dump_every = 0
thermo_every = $3
checkpoint_every = 0
checkpoint_minutes = 0
[contacts]
log = false
TOML
}

# GAMMA_T in the environment (default 0): the tangential damping of both
# codes (LAMMPS: gamma_t and dampflag 1; with 0, dampflag 0 turns it off).
lammps_tangential_damping() {
  if [[ "$(calc "${GAMMA_T:-0} != 0")" == 1 ]]; then echo "${GAMMA_T} 0.5 1"; else echo "NULL 0.5 0"; fi
}

# lammps_input DATA STEPS THERMO [ANGLE [PROCESSORS_LINE]]: the same run for
# LAMMPS, printing the mobile grains' kinetic energies at each thermo row.
# newton on (LAMMPS's default): its loop on chute_20000 is 2% faster on one
# rank and 5% on two than with newton off, which these benches used until
# session 11.
lammps_input() {
  local sin cos
  read -r sin cos < <(/usr/bin/python3 -c "import math; t = math.radians(${4:-24.0}); print(repr(math.sin(t)), repr(math.cos(t)))")
  cat <<LMP
units lj
atom_style sphere
dimension 3
boundary p p f
comm_modify vel yes
newton on
${5:-}
read_data $1
neighbor 0.1 bin
neigh_modify delay 0 every 1 check yes exclude type 2 2
pair_style gran/hooke/history 200000 NULL 50 $(lammps_tangential_damping)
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
thermo_modify norm no format float %.10g
thermo $3
run $2
LMP
}
