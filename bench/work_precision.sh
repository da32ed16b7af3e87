#!/usr/bin/env bash
# Work-precision of the time step (issue 5): for dt from 2.5e-5 to the
# stability limit, run time per tau and the errors of a head-on collision
# (e_n, t_c against the closed form), of the energy budget of a flowing run
# and of its v_x and phi profiles against a dt = 2.5e-5 reference, with the
# chaotic noise floor; see bench/work_precision.py.
#
#   bench/work_precision.sh [BUILD_DIR] [TIME_TAU] [DTS]     (DTS comma-separated)
#
# Writes bench/results/work_precision.txt, .json and .png.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
time_tau=${2:-0.5}
dts=${3:-2.5e-5,5e-5,1e-4,2e-4,4e-4,8e-4}
load_before=$(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$root/bench/results"
header="# work_precision.sh $(date -u '+%F %H:%M') UTC
# machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/^Mem/{print $2}') GiB, $(g++ --version | head -1), commit $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- engine cli io || echo '+dirty'), load average before $load_before"
/usr/bin/python3 "$root/bench/work_precision.py" "$build" "$root/bench/results/work_precision.txt" \
  "$root/bench/results/work_precision.png" --time "$time_tau" --dts "$dts" --work "$work" --header "$header"
echo "# load average after $(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')" | tee -a "$root/bench/results/work_precision.txt"
