#!/usr/bin/env bash
# Analysis at the paper's scale (issue 4, point 8): plugflow-analyze
# profiles, steady, plug and rheology on synthetic run folders of the
# H = 300 d slab (125000 grains, bench/make_synthetic_dump) with 25, 50 and
# 100 frames, on 2 threads, timed with /usr/bin/time -v: wall time and peak
# RSS (median of RUNS). Streaming shows as a peak RSS that does not grow with
# the frames, and a profiles time linear in them.
#
#   bench/analysis_scale.sh [BUILD_DIR] [RUNS]     (default build/, 3 runs)
#   GRAINS=N FRAMES="25 50 100" OUT=FILE bench/analysis_scale.sh ...   other sizes, another result file
#
# The dumps are written once into a temporary folder (about 21 MB per frame
# at 125000 grains) and removed at the end. They are read from the page
# cache (just written): a dump read cold from disk adds its size over the
# disk's read rate. Results are printed and written to
# bench/results/analysis_scale.txt with the machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(mkdir -p "${1:-$root/build}" && cd "${1:-$root/build}" && pwd)
runs=${2:-3}
grains=${GRAINS:-125000}
frame_counts=${FRAMES:-25 50 100}
threads=2

analyze=$build/plugflow-analyze
generate=$build/bench/make_synthetic_dump
if [[ ! -x $analyze || ! -x $generate ]]; then
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$build" -j "$(nproc)" --target plugflow-analyze make_synthetic_dump
fi
if [[ ! -x /usr/bin/time ]]; then
  echo "analysis_scale: /usr/bin/time missing; installing it (apt-get install time)" >&2
  if [[ $(id -u) -eq 0 ]]; then apt-get install -y time >/dev/null; else sudo apt-get install -y time >/dev/null; fi
fi

work=$(mktemp -d "${TMPDIR:-/tmp}/plugflow_analysis_scale.XXXXXX")
trap 'rm -rf "$work"' EXIT

# The synthetic runs tilt at t = 5 tau and flow for 100 tau: the window
# [5, 105] holds every flow frame (explicit, so the bench does not depend on
# the default window of profiles).
from=5
to=105

median() { sort -g | awk '{a[NR]=$1} END{print (NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2}'; }
# Wall seconds and peak RSS (kB) of one command, from /usr/bin/time -v.
measure() {
  local log=$work/time.log
  if ! OMP_NUM_THREADS=$threads /usr/bin/time -v -o "$log" "$@" >"$work/out.log" 2>"$work/err.log"; then
    echo "analysis_scale: failed: $*" >&2
    cat "$work/err.log" >&2
    exit 1
  fi
  awk -F': ' '/Elapsed \(wall clock\)/{n=split($2,p,":"); s=0; for(i=1;i<=n;i++) s=s*60+p[i]; w=s}
              /User time \(seconds\)|System time \(seconds\)/{c+=$2}
              /Maximum resident set size/{r=$2} END{print w, c, r}' "$log"
}

rows=()
gen_lines=()
for frames in $frame_counts; do
  dir=$work/f$frames
  t0=$(date +%s.%N)
  line=$("$generate" "$dir" --grains "$grains" --frames "$frames")
  gen_lines+=("f$frames: ${line#*: }")
  t1=$(date +%s.%N)
  size_mb=$(du -m "$dir/dump.h5" | cut -f1)
  echo "generated $dir ($frames frames, $size_mb MB) in $(echo "$t1 - $t0" | bc -l | xargs printf '%.1f') s" >&2
  for cmd in profiles steady plug rheology; do
    args=("$analyze" "$cmd" "$dir")
    [[ $cmd == profiles ]] && args+=(--from "$from" --to "$to")
    walls=() cpus=() rsss=()
    for r in $(seq "$runs"); do
      read -r w c k < <(measure "${args[@]}")
      walls+=("$w")
      cpus+=("$c")
      rsss+=("$k")
    done
    wall=$(printf '%s\n' "${walls[@]}" | median)
    cpu=$(printf '%s\n' "${cpus[@]}" | median)
    rss_kb=$(printf '%s\n' "${rsss[@]}" | median)
    rows+=("$(printf '%-10s %7d %8.2f %8.2f %12.1f %12.0f %9d   %s' "$cmd" "$frames" "$wall" "$cpu" "$(echo "$rss_kb / 1024" | bc -l)" \
      "$(echo "$rss_kb * 1024 / $grains" | bc -l)" "$size_mb" "${walls[*]}")")
    echo "${rows[-1]}" >&2
  done
done

commit=$(git -C "$root" rev-parse --short HEAD 2>/dev/null || echo unknown)
dirty=$(git -C "$root" status --porcelain -- analysis bench cli io 2>/dev/null | grep -q . && echo " + uncommitted changes" || true)
out=${OUT:-$root/bench/results/analysis_scale.txt}
mkdir -p "$root/bench/results"
{
  echo "# plugflow-analyze at scale, $(date -u +%F): $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores,"
  echo "# $(free -g | awk '/^Mem:/{print $2}') GB memory, $(g++ --version | head -1), commit $commit$dirty, OMP_NUM_THREADS=$threads"
  echo "# synthetic runs (bench/make_synthetic_dump): $grains grains, H300 scene; profiles over [$from, $to] tau (every flow frame)"
  for l in "${gen_lines[@]}"; do echo "#   $l"; done
  echo "# median of $runs runs (/usr/bin/time -v, page cache warm) of wall time, CPU time (user + system, all threads)"
  echo "# and peak resident set; load average at the end: $(cut -d' ' -f1-3 /proc/loadavg) (a shared machine: wall is noisy)"
  printf '%-10s %7s %8s %8s %12s %12s %9s   %s\n' command frames "wall s" "CPU s" "peak RSS MB" "RSS B/grain" "dump MB" "wall of each run, s"
  for r in "${rows[@]}"; do echo "$r"; done
} | tee "$out"
