#!/usr/bin/env bash
# A against B (and C ...) on this machine's two phases: alternating runs of
# the same scene by each variant, every round tagged with the core-to-core
# latency measured just before it (build/bench/core_to_core), and the
# medians and ratios to the first variant printed per phase.
#
#   bench/phase_ab.sh STATE.data|RUN_DIR|SCENE.toml STEPS ROUNDS VARIANT...
#
# Why per phase: the hypervisor moves the two vCPUs between sharing a die
# (a cache line crosses in about 60 ns: the near phase) and not (about 230
# ns: far) from minute to minute, and a 2-thread run's time follows it by
# up to 1.3 x (bench/README.md, sessions 16, 30 and 31). A median over
# rounds of both phases then measures the mix of phases more than the
# change; runs in one phase compare like with like.
#
# Each VARIANT is a command prefix for `run`, e.g. "build/plugflow" and
# "/tmp/old/plugflow", or "PLUGFLOW_BLOCK_TIMES=1 build/plugflow" (words
# of the form NAME=value go to the environment). STATE as for
# bench/vs_lammps.sh (a run directory's law and tilt come from its
# scene.toml); a scene file is run as it is. THREADS (default 2) and FAR_NS
# (default 150: the latency from which a round counts as far) in the
# environment. Prints the table and writes it to
# bench/results/phase_ab_<state>.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
# shellcheck source=bench/common.sh
source "$root/bench/common.sh"
usage="usage: phase_ab.sh STATE.data|RUN_DIR|SCENE.toml STEPS ROUNDS VARIANT..."
state=${1:?$usage}
steps=${2:?$usage}
rounds=${3:?$usage}
shift 3
(($# >= 1)) || { echo "phase_ab.sh: no variant given ($usage)" >&2; exit 2; }
[[ $steps =~ ^[1-9][0-9]*$ ]] || { echo "phase_ab.sh: STEPS = '$steps': wanted an integer > 0" >&2; exit 2; }
[[ $rounds =~ ^[1-9][0-9]*$ ]] || { echo "phase_ab.sh: ROUNDS = '$rounds': wanted an integer > 0" >&2; exit 2; }
threads=${THREADS:-2}
far_ns=${FAR_NS:-150}
need phase_ab.sh "$plugflow"
[[ -n $c2c_before ]] ||
  { echo "phase_ab.sh: $(dirname "$plugflow")/bench/core_to_core not built (tools/build builds it): it tells the phases apart" >&2; exit 2; }
# The words of a variant: NAME=value ones first (the environment), then
# the binary and its arguments before `run`.
split_variant() {
  envs=() cmd=()
  local word
  for word in $1; do
    if ((${#cmd[@]} == 0)) && [[ $word =~ ^[A-Za-z_][A-Za-z0-9_]*= ]]; then envs+=("$word"); else cmd+=("$word"); fi
  done
}
for v in "$@"; do
  split_variant "$v"
  ((${#cmd[@]} > 0)) || { echo "phase_ab.sh: variant '$v' names no binary" >&2; exit 2; }
  [[ -x $(command -v "${cmd[0]}" || true) ]] || { echo "phase_ab.sh: variant '$v': ${cmd[0]} is not an executable" >&2; exit 2; }
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [[ $state == *.toml ]]; then
  [[ -f $state ]] || { echo "phase_ab.sh: $state: no such file" >&2; exit 2; }
  scene=$(cd "$(dirname "$state")" && pwd)/$(basename "$state")
  name=$(basename "$state" .toml)
  # (a scene's steps are its own: STEPS is only recorded)
else
  load_state phase_ab.sh "$state" "$work" > /dev/null
  law_defaults
  plugflow_scene "$work/start.data" "$steps" "$steps" "${ANGLE:-${SCENE_ANGLE:-24}}" > "$work/scene.toml"
  scene=$work/scene.toml
fi
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
: > "$work/rows"
for ((r = 1; r <= rounds; ++r)); do
  ns=$(core_to_core)
  ns=${ns% ns}
  [[ -n $ns ]] || { echo "phase_ab.sh: core_to_core printed no latency: the round's phase is unknown" >&2; exit 1; }
  k=0
  for v in "$@"; do
    k=$((k + 1))
    split_variant "$v"
    env "${envs[@]}" "${cmd[@]}" run "$scene" -o "$work/run" --overwrite --threads "$threads" > "$work/out" 2>&1 ||
      { echo "phase_ab.sh: variant '$v' failed:" >&2; tail -5 "$work/out" >&2; exit 1; }
    t=$(loop_seconds "$work/run")
    [[ -n $t ]] || { echo "phase_ab.sh: variant '$v' printed no 'done: N steps in T s' line:" >&2; tail -5 "$work/out" >&2; exit 1; }
    echo "$ns $k $t" >> "$work/rows"
  done
  echo "round $r/$rounds: core to core $ns ns, $(tail -n $# "$work/rows" | awk '{printf "%s ", $3}')s" >&2
done
out="$root/bench/results/phase_ab_$name.txt"
mkdir -p "$root/bench/results"
{
  machine
  echo "# scene: $state, $steps steps, $threads thread(s); $rounds rounds, the variants alternating; a round is far from $far_ns ns core to core"
  k=0
  for v in "$@"; do k=$((k + 1)); echo "# variant $k: $v"; done
  /usr/bin/python3 - "$work/rows" "$far_ns" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1])]
far_ns = float(sys.argv[2])
print("%-6s %7s %7s %10s %16s %8s" % ("phase", "variant", "rounds", "median s", "(min-max)", "ratio"))
for phase, in_phase in (("near", lambda ns: ns < far_ns), ("far", lambda ns: ns >= far_ns)):
    times = {}
    for ns, k, t in rows:
        if in_phase(float(ns)):
            times.setdefault(int(k), []).append(float(t))
    if not times:
        print("%-6s (no round)" % phase)
        continue
    first = statistics.median(times[1]) if 1 in times else None
    for k in sorted(times):
        m = statistics.median(times[k])
        ratio = "%8.3f" % (m / first) if first else "       -"
        print("%-6s %7d %7d %10.4f %16s %s" % (phase, k, len(times[k]), m,
                                             "(%.4g-%.4g)" % (min(times[k]), max(times[k])), ratio))
print("# ratio: the variant's median over the first's in the same phase (below 1: faster)")
PY
} | tee "$out"
