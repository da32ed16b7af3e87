#!/usr/bin/env bash
# Where the run fails as dt is raised past the limit `plugflow check`
# predicts (issue 5): each dt runs the dense flowing state for the same
# simulated time with --force; records the exit status (3 = numerical
# failure), the step and message of the failure, dt_fail / dt_limit, and for
# runs that do not fail how far the energy budget drifted: the residual
# R = dKE + dU_springs - W_gravity + D_normal + D_friction - W_cohesion, which
# velocity Verlet keeps at O(dt^2) while stable, relative to W_gravity, and
# the engine's own budget_residual (the discrete identity; round-off at any dt).
#
#   bench/stability.sh [BUILD_DIR] [TIME_TAU] [FACTORS...]
#
# State: tests/data/restart/dense_pile.lmp; scene bench/scenes/stab_dense.toml
# (the paper's law with A = 0.8, ell = 0.01). Writes bench/results/stability.txt.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
time_tau=${2:-2}
shift 2 || shift $#
factors=${*:-0.9 1.0 1.15 1.3 1.5 1.75 2.0 2.15 2.3 2.45 2.65 3.0 4.0}
load_before=$(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$root/tests/data/restart/dense_pile.lmp" "$work/state.lmp"
cp "$root/bench/scenes/stab_dense.toml" "$work/base.toml"
limit=$("$build/plugflow" check "$work/base.toml" | sed -n 's/.*stability limit \([0-9.e+-]*\).*/\1/p')
: > "$work/rows"
for f in $factors; do
  dt=$(/usr/bin/python3 -c "print('%.4g' % ($f * $limit))")
  steps=$(/usr/bin/python3 -c "print(round($time_tau / $dt))")
  sed -e "s/^dt = .*/dt = $dt/" -e "s/^steps = .*/steps = $steps/" "$work/base.toml" > "$work/s_$f.toml"
  set +e
  "$build/plugflow" run "$work/s_$f.toml" -o "$work/r_$f" --overwrite --force --threads 2 > /dev/null 2> "$work/err_$f"
  rc=$?
  set -e
  msg=$(grep -m1 'numerical failure\|error' "$work/err_$f" | sed 's/^plugflow run: //' || true)
  echo "$f|$dt|$steps|$rc|$msg" >> "$work/rows"
done
out="$root/bench/results/stability.txt"
mkdir -p "$root/bench/results"
{
  echo "# stability.sh $(date -u '+%F %H:%M') UTC"
  echo "# machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/^Mem/{print $2}') GiB, $(g++ --version | head -1), commit $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- engine cli io || echo '+dirty'), load average before $load_before"
  echo "# state: dense_pile.lmp (3300 mobile grains, 10 x 10, theta 24), A = 0.8, ell = 0.01, gamma_t = 0, $time_tau tau at each dt, 2 threads, --force"
  echo "# predicted stability limit (plugflow check): $limit"
  /usr/bin/python3 - "$work" "$limit" <<'PY'
import sys, re, h5py, numpy as np
work, limit = sys.argv[1], float(sys.argv[2])
print(f"{'dt/limit':>8} {'dt':>10} {'exit':>4} {'fail step':>9} {'t fail':>7} {'rows to':>7} {'R/W_g end':>10} {'max|R|/W_g':>10} {'D_n/W_g':>8} {'engine res':>10} {'KE max/KE0':>10} {'overlap max':>11}")
messages = []
for line in open(f"{work}/rows"):
    f, dt, steps, rc, msg = line.rstrip("\n").split("|", 4)
    dt = float(dt)
    m = re.search(r"at step (\d+)", msg)
    fail = int(m.group(1)) if m else None
    if msg:
        messages.append(f"#   {float(f):.2f} x limit: {msg}")
    try:
        o = h5py.File(f"{work}/r_{f}/dump.h5", "r", swmr=True)["observables"]
        v = lambda k: o[k]["value"][:]
        d = lambda k: v(k) - v(k)[0]
        ke = v("kinetic_translational") + v("kinetic_rotational")
        R = (ke - ke[0]) + d("energy_normal_spring") + d("energy_tangential_spring") - d("work_gravity") \
            + d("dissipation_normal") + d("dissipation_friction") - d("work_cohesion")
        wg = d("work_gravity")
        relend = R[-1] / wg[-1] if wg[-1] else float("nan")
        relmax = np.nanmax(np.abs(R)) / wg[-1] if wg[-1] else float("nan")
        dn = d("dissipation_normal")[-1] / wg[-1] if wg[-1] else float("nan")
        eng = v("budget_residual")[-1]
        kemax = np.nanmax(ke) / ke[0]
        ovl = np.nanmax(v("max_overlap"))
        ran = int(o["kinetic_translational"]["step"][-1])
    except Exception:  # no dump (failed before the first row)
        relmax = relend = dn = eng = kemax = ovl = float("nan"); ran = 0
    print(f"{float(f):8.2f} {dt:10.4g} {rc:>4} {fail if fail is not None else '-':>9} "
          f"{(fail * dt if fail is not None else float('nan')):7.3f} {ran:>7} {relend:10.3g} {relmax:10.3g} {dn:8.3f} {eng:10.2g} {kemax:10.3g} {ovl:11.3g}")
print("# R = dKE + dU_normal_spring + dU_tangential_spring - W_gravity + D_normal + D_friction - W_cohesion (zero but for the")
print("#   time-step error of the normal spring's discrete work); engine res = budget_residual at the last row")
print("#   relative to W_gravity at the end; max|R|/W_g: largest |R| over the run / final W_gravity")
print("# D_n/W_g: energy taken out by normal damping / gravity work (an unstable contact mode is heated and damped)")
print("# rows to: step of the last observables row; overlap max: largest max_overlap row (d); the engine stops at 0.25 d")
print("# messages (stderr of plugflow run):")
print("\n".join(messages) if messages else "#   none")
PY
  echo "# load average after $(cut -d' ' -f1-3 /proc/loadavg | tr ' ' ',')"
} | tee "$out"
