#!/usr/bin/env bash
# A dense, flowing chute state of N grains as a LAMMPS data file, the shared
# starting point of bench/vs_lammps.sh, bench/scaling.sh and bench/memory.sh.
#
#   bench/make_chute_state.sh N OUT_DATA [cut|wide]
#
# The cell: bench/scenes/chute_cell.toml (5 x 5 box, rough base, 2580
# grains, H about 100, A = 0, settled, tilted to 24 degrees, 3 tau of flow),
# run by plugflow and exported with `plugflow export-lammps` to
# chute_cell.data beside OUT_DATA (made once, cached). The state: the cell
# tiled 8 x 2 into the paper's 40 x 10 box (about 42000 grains, H = 100),
# or 8 x 6 into 40 x 30 when N is above that (about 125000); then the whole
# base and the N - base lowest mobile grains (N = 20000: H about 50; 5000:
# H about 12; the cut top is dense, its grains keep their velocities). Ids:
# cell id + copy * (largest cell id). Settling 42000 grains from scratch
# costs 16 times the cell, 125000 48 times; the copies are identical at the
# start and drift apart by round-off, which cost per grain-step does not see.
# wide: the same H = 100 slab at every N, the box scaled instead: as many
# cells as make about N (5000: 2 cells, 10 x 5; 20000: 8, 20 x 10; 42000:
# 16, 20 x 20; 125000: 48, 40 x 30), not cut.
# Cached: does nothing if OUT_DATA exists. PLUGFLOW=path/to/plugflow
# overrides build/plugflow.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
plugflow=${PLUGFLOW:-$root/build/plugflow}
n=${1:?usage: make_chute_state.sh N OUT_DATA}
out=${2:?usage: make_chute_state.sh N OUT_DATA [cut|wide]}
shape=${3:-cut}
[[ $shape == cut || $shape == wide ]] || { echo "make_chute_state.sh: shape $shape: expected cut or wide" >&2; exit 2; }
if [[ -s $out ]]; then echo "$out: exists (cached)"; exit 0; fi
dir=$(dirname "$out")
mkdir -p "$dir"
cell="$dir/chute_cell.data"
if [[ ! -s $cell ]]; then
  run=$(mktemp -d "${TMPDIR:-/tmp}/chute_cell_XXXX")
  trap 'rm -rf "$run"' EXIT
  echo "making $cell from bench/scenes/chute_cell.toml (settle, tilt, 3 tau of flow)"
  "$plugflow" run "$root/bench/scenes/chute_cell.toml" -o "$run/run" --overwrite
  "$plugflow" export-lammps "$run/run" -o "$cell.tmp"
  cp "$run/run/log.txt" "$cell.log"
  mv "$cell.tmp" "$cell"
fi
/usr/bin/python3 - "$cell" "$out.tmp" "$n" "$shape" <<'PY'
import sys
cell, out, n_want, shape = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
atoms, vels, box = [], {}, {}
section = None
for line in open(cell):
    s = line.split("#")[0].strip()
    if not s:
        continue
    if s.startswith("Atoms"): section = "atoms"; continue
    if s.startswith("Velocities"): section = "vel"; continue
    f = s.split()
    if section is None:
        if f[-1] in ("xhi", "yhi", "zhi"): box[f[-1]] = (float(f[0]), float(f[1]))
    elif section == "atoms":
        atoms.append(f)
    else:
        vels[f[0]] = f[1:]
assert len(atoms) == len(vels)
(xlo, xhi), (ylo, yhi), (zlo, zhi) = box["xhi"], box["yhi"], box["zhi"]
lx, ly = xhi - xlo, yhi - ylo
if shape == "cut":
    nx, ny = (8, 2) if n_want <= 1.05 * 16 * len(atoms) else (8, 6)
else:  # the most nearly square tiling of round(N / cell) cells, x the longer side
    cells = max(1, round(n_want / len(atoms)))
    ny = max(d for d in range(1, int(cells ** 0.5) + 1) if cells % d == 0)
    nx = cells // ny
    n_want = cells * len(atoms)
max_id = max(int(a[0]) for a in atoms)
grains = []  # (frozen, z, atom fields, velocity fields)
for cy in range(ny):
    for cx in range(nx):
        c = cy * nx + cx
        for a in atoms:
            fields = [str(int(a[0]) + c * max_id), a[1], a[2], a[3], repr(float(a[4]) + cx * lx),
                      repr(float(a[5]) + cy * ly)] + a[6:]
            grains.append((a[1] == "2", float(a[6]), fields, vels[a[0]]))
frozen = [g for g in grains if g[0]]
mobile = sorted((g for g in grains if not g[0]), key=lambda g: g[1])
mobile = mobile[:max(0, n_want - len(frozen))]
keep = sorted(frozen + mobile, key=lambda g: int(g[2][0]))
with open(out, "w") as o:
    o.write(f"plugflow chute state: {cell} tiled {nx} x {ny}, {len(keep)} grains ({len(frozen)} frozen)\n\n")
    o.write(f"{len(keep)} atoms\n2 atom types\n\n{xlo!r} {xlo + nx * lx!r} xlo xhi\n{ylo!r} {ylo + ny * ly!r} ylo yhi\n")
    o.write(f"{zlo!r} {zhi!r} zlo zhi\n\nAtoms # sphere\n\n")
    o.writelines(" ".join(g[2]) + "\n" for g in keep)
    o.write("\nVelocities\n\n")
    o.writelines(" ".join([g[2][0]] + g[3]) + "\n" for g in keep)
top = max(g[1] for g in mobile) if mobile else 0.0
print(f"{out}: {len(keep)} grains ({len(frozen)} frozen), box {nx * lx:g} x {ny * ly:g}, mobile grains up to z = {top:.1f}")
PY
mv "$out.tmp" "$out"
