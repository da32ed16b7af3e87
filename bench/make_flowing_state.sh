#!/usr/bin/env bash
# A chute state after a while of free flow, as a LAMMPS data file: the
# state IN_DATA (e.g. bench/make_chute_state.sh 20000 ...) run for TAU
# tau (default 15) at 24 degrees, A = 0, dt 1e-4, skin 0.1, then exported
# with `plugflow export-lammps`. bench/vs_lammps.sh on it compares the two
# codes where the flow is fast and the lists rebuild often (chute_20000
# after 15 tau: kinetic energy 6.6 x the start's, a list build every 180
# steps; about 90 s on 2 threads).
#
#   bench/make_flowing_state.sh IN_DATA OUT_DATA [TAU]
#
# Cached: does nothing if OUT_DATA exists. PLUGFLOW=path/to/plugflow
# overrides build/plugflow.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
source "$root/bench/common.sh"
in=${1:?usage: make_flowing_state.sh IN_DATA OUT_DATA [TAU]}
out=${2:?usage: make_flowing_state.sh IN_DATA OUT_DATA [TAU]}
tau=${3:-15}
[[ -s $in ]] || { echo "make_flowing_state.sh: $in: no such data file (bench/make_chute_state.sh makes one)" >&2; exit 2; }
[[ $tau =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "make_flowing_state.sh: TAU $tau: expected a positive number of tau" >&2; exit 2; }
if [[ -s $out ]]; then echo "$out: exists (cached)"; exit 0; fi
steps=$(/usr/bin/python3 -c "import sys; print(max(1, round(float(sys.argv[1]) / 1e-4)))" "$tau")
work=$(mktemp -d "${TMPDIR:-/tmp}/flowing_state_XXXX")
trap 'rm -rf "$work"' EXIT
# The chute physics of every bench (bench/common.sh), checkpointed once at the end.
plugflow_scene "$(cd "$(dirname "$in")" && pwd)/$(basename "$in")" "$steps" 10000 |
  sed "s/^checkpoint_every = 0$/checkpoint_every = $steps/" > "$work/scene.toml"
echo "running $in for $tau tau ($steps steps)"
"$plugflow" run "$work/scene.toml" -o "$work/run"
mkdir -p "$(dirname "$out")"
"$plugflow" export-lammps "$work/run" -o "$out.tmp"
mv "$out.tmp" "$out"
echo "$out: written"
