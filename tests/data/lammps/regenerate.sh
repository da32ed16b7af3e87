#!/bin/sh
# Regenerate the LAMMPS reference cases: inputs from generate.py, then one
# serial LAMMPS run per case (Debian's /usr/bin/lmp, GRANULAR package).
# Usage: ./regenerate.sh [case ...]      (default: all cases)
set -eu
cd "$(dirname "$0")"
LMP=${LMP:-/usr/bin/lmp}
PY=${PY:-/usr/bin/python3}
CASES=${*:-"pair_oblique pair_oblique_damped pair_head_on base_roll pile_periodic"}
"$PY" generate.py $CASES
for c in $CASES; do
    echo "== $c"
    ( cd "$c" && rm -f ref.dump && "$LMP" -in in.lmp -log log.lammps -screen none \
        && grep -E "^(Loop time|Neighbor list builds|Dangerous builds)" log.lammps \
        && if grep -q -E "ERROR|WARNING" log.lammps; then grep -E "ERROR|WARNING" log.lammps; fi \
        && rm -f log.lammps ) \
        || { echo "LAMMPS failed for $c (see $c/log.lammps)"; exit 1; }
done
