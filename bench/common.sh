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
  echo "# load average before: $load_before; after: $(cut -d' ' -f1-3 /proc/loadavg); OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-unset (OpenMP default)}; OpenMP runtime $(ldd "$plugflow" 2>/dev/null | grep -oE 'lib(g|i)?omp[^ ]*' | head -1)"
  [[ -n $c2c_before ]] && echo "# core to core (build/bench/core_to_core, one way): before ${c2c_before}, after $(core_to_core)"
  return 0
}

calc() { awk "BEGIN { print $* }"; }  # arithmetic that takes 1e9 and 1.2e+03

# need SCRIPT COMMAND...: exits with status 2, naming SCRIPT, the first
# COMMAND not found (plugflow: the build; lmp and mpirun: Debian's lammps and
# Open MPI, which tools/deps installs).
need() {
  local script=$1 c
  shift
  for c in "$@"; do
    if [[ $c == "$plugflow" ]]; then
      [[ -x $plugflow ]] || { echo "$script: $plugflow not built (run tools/build, or set PLUGFLOW=path/to/plugflow)" >&2; exit 2; }
    elif ! command -v "$c" > /dev/null; then
      echo "$script: $c not found (run tools/deps: it installs Debian's lammps and Open MPI)" >&2
      exit 2
    fi
  done
}

# loop_seconds RUN_DIR: the seconds of a plugflow run's stepping loop, from
# the "done: N steps in T s, ..." line of RUN_DIR/log.txt (without the
# step-0 output and the end-of-run checkpoint); empty if the run wrote none.
loop_seconds() { sed -n 's/^done: [0-9]* steps in \([^ ]*\) s,.*/\1/p' "$1/log.txt"; }

# count_atoms DATA [TYPE]: atoms in a LAMMPS data file (of TYPE only, if given)
count_atoms() {
  awk -v t="${2:-}" '/^Atoms/{a=1;next} /^Velocities/{a=0} a && NF>=7 && (t == "" || $2 == t) {n++} END{print n}' "$1"
}

# The law both codes run (SPEC 3 at A = 0), from the environment, else the
# paper's values: KN, KT, GAMMA_N, GAMMA_T, MU, DT, SKIN, G, and SKIN_AUTO
# (plugflow's neighbour.skin_auto: true, its default; LAMMPS keeps SKIN) (the angle is
# each function's argument). law_of_scene puts a plugflow scene's there.
law_defaults() {
  KN=${KN:-200000.0} KT=${KT:-57142.857142857145} GAMMA_N=${GAMMA_N:-50.0} GAMMA_T=${GAMMA_T:-0.0}
  MU=${MU:-0.5} DT=${DT:-1e-4} SKIN=${SKIN:-0.1} G=${G:-1.0} SKIN_AUTO=${SKIN_AUTO:-true}
}

# law_of_scene SCENE.toml: sets KN ... G and SCENE_ANGLE from a plugflow
# scene (a run directory's scene.toml has every key); a variable already
# set in the environment wins. Exits with status 2, naming the file and the
# key, if the scene has cohesion (LAMMPS has no such law) or a key is not a
# number.
law_of_scene() {
  local assignments
  assignments=$(/usr/bin/python3 - "$1" <<'PY'
import sys, tomllib
path = sys.argv[1]
try:
    with open(path, "rb") as f:
        scene = tomllib.load(f)
except (OSError, tomllib.TOMLDecodeError) as e:
    sys.exit(f"{path}: cannot read the scene: {e}")
def get(table, key, default):
    value = scene.get(table, {}).get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        sys.exit(f"{path}: {table}.{key} = {value!r}: wanted a number")
    return float(value)
if get("cohesion", "A", 0.0) != 0.0:
    sys.exit(f"{path}: cohesion.A = {get('cohesion', 'A', 0.0)!r}: LAMMPS gran/hooke/history has no cohesion; wanted A = 0")
kn = get("contact", "kn", 2e5)
for name, value in [("KN", kn), ("KT", get("contact", "kt", kn * 2.0 / 7.0)),
                    ("GAMMA_N", get("contact", "gamma_n", 50.0)), ("GAMMA_T", get("contact", "gamma_t", 0.0)),
                    ("MU", get("contact", "mu", 0.5)), ("DT", get("run", "dt", 1e-4)),
                    ("SKIN", get("neighbour", "skin", 0.1)), ("G", get("gravity", "g", 1.0)),
                    ("SCENE_ANGLE", get("gravity", "angle_deg", 22.0))]:
    print(f"{name}={value!r}")
skin_auto = scene.get("neighbour", {}).get("skin_auto", True)
if not isinstance(skin_auto, bool):
    sys.exit(f"{path}: neighbour.skin_auto = {skin_auto!r}: wanted true or false")
print(f"SKIN_AUTO={'true' if skin_auto else 'false'}")
PY
  ) || exit 2
  local line name
  while IFS= read -r line; do
    name=${line%%=*}
    [[ -z ${!name:-} ]] && printf -v "$name" '%s' "${line#*=}"
  done <<< "$assignments"
  return 0
}

# load_state SCRIPT STATE WORK: the state a bench runs from, as
# WORK/start.data: a LAMMPS data file as it is, or a plugflow run
# directory's newest checkpoint (`$plugflow export-lammps`) with its
# scene's law and tilt (law_of_scene). Sets `name`: the file's name without
# .data, or the directory's. Exits with status 2, naming SCRIPT, if STATE
# is neither.
load_state() {
  local script=$1 state=$2 work=$3
  if [[ -d $state ]]; then
    [[ -f $state/scene.toml ]] || { echo "$script: $state: no scene.toml (wanted a plugflow run directory)" >&2; exit 2; }
    law_of_scene "$state/scene.toml"
    "$plugflow" export-lammps "$state" -o "$work/start.data"
    name=$(basename "$(cd "$state" && pwd)")
  else
    [[ -f $state ]] || { echo "$script: $state: no such file" >&2; exit 2; }
    cp "$state" "$work/start.data"
    name=$(basename "$state" .data)
  fi
}

# plugflow_scene DATA STEPS THERMO [ANGLE]: a plugflow scene that runs the
# state in DATA (type 2 frozen) for STEPS steps with nothing written but the
# log and an observables row every THERMO steps.
plugflow_scene() {
  law_defaults
  cat <<TOML
[initial]
lammps_data = "$1"
frozen_types = [2]
[gravity]
angle_deg = ${4:-24.0}
g = $G
[contact]
kn = $KN
kt = $KT
gamma_n = $GAMMA_N
gamma_t = $GAMMA_T
mu = $MU
[cohesion]
A = 0.0
[neighbour]
skin = $SKIN
skin_auto = $SKIN_AUTO
[run]
dt = $DT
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

# LAMMPS's gamma_t, xmu and dampflag for GAMMA_T and MU (gamma_t and
# dampflag 1; with GAMMA_T = 0, dampflag 0 turns the damping off).
lammps_tangential_damping() {
  law_defaults
  if [[ "$(calc "$GAMMA_T != 0")" == 1 ]]; then echo "$GAMMA_T $MU 1"; else echo "NULL $MU 0"; fi
}

# lammps_input DATA STEPS THERMO [ANGLE [PROCESSORS_LINE]]: the same run for
# LAMMPS, printing the mobile grains' kinetic energies at each thermo row.
# newton on (LAMMPS's default): its loop on chute_20000 is 2% faster on one
# rank and 5% on two than with newton off, which these benches used until
# session 11.
lammps_input() {
  local sin cos
  law_defaults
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
neighbor $SKIN bin
neigh_modify delay 0 every 1 check yes exclude type 2 2
pair_style gran/hooke/history $KN $KT $GAMMA_N $(lammps_tangential_damping)
pair_coeff * *
group mobile type 1
group base type 2
fix 1 mobile nve/sphere
fix 2 base freeze
fix 3 mobile gravity $G vector $sin 0 -$cos
timestep $DT
compute ke mobile ke
compute rke mobile erotate/sphere
thermo_style custom step c_ke c_rke
thermo_modify norm no format float %.10g
thermo $3
run $2
LMP
}
