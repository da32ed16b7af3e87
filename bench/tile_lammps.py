#!/usr/bin/python3
"""Tile a LAMMPS data file (atom_style sphere, Velocities) NX x NY times in
the periodic x and y directions, ids renumbered, optionally perturbing one
grain's x velocity (to measure chaotic divergence).

  bench/tile_lammps.py IN OUT [--nx N] [--ny N] [--perturb DV]
"""
import argparse


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("inp")
    ap.add_argument("out")
    ap.add_argument("--nx", type=int, default=1)
    ap.add_argument("--ny", type=int, default=1)
    ap.add_argument("--perturb", type=float, default=0.0, help="added to vx of the last mobile grain")
    a = ap.parse_args()
    lines = open(a.inp).read().splitlines()
    box = {}
    atoms, vels, section = [], {}, None
    for line in lines:
        s = line.split()
        if not s:
            continue
        if len(s) >= 4 and s[2] in ("xlo", "ylo", "zlo"):
            box[s[2][0]] = (float(s[0]), float(s[1]))
        elif s[0] == "Atoms":
            section = "atoms"
        elif s[0] == "Velocities":
            section = "vel"
        elif section == "atoms":
            atoms.append(s)
        elif section == "vel":
            vels[s[0]] = s[1:]
    lx = box["x"][1] - box["x"][0]
    ly = box["y"][1] - box["y"][0]
    n = len(atoms) * a.nx * a.ny
    out_atoms, out_vels = [], []
    new_id = 0
    for ix in range(a.nx):
        for iy in range(a.ny):
            for s in atoms:
                new_id += 1
                x = float(s[4]) + ix * lx
                y = float(s[5]) + iy * ly
                img = " ".join(s[7:10]) if len(s) >= 10 else "0 0 0"
                out_atoms.append(f"{new_id} {s[1]} {s[2]} {s[3]} {x!r} {y!r} {s[6]} {img}")
                v = [float(c) for c in vels.get(s[0], ["0"] * 6)]
                out_vels.append([new_id] + v)
    if a.perturb:
        for k in range(len(out_atoms) - 1, -1, -1):
            if out_atoms[k].split()[1] == "1":
                out_vels[k][1] += a.perturb
                break
    with open(a.out, "w") as f:
        f.write(f"tiled {a.nx} x {a.ny} from {a.inp}\n\n{n} atoms\n2 atom types\n\n")
        f.write(f"{box['x'][0]} {box['x'][0] + a.nx * lx} xlo xhi\n")
        f.write(f"{box['y'][0]} {box['y'][0] + a.ny * ly} ylo yhi\n")
        f.write(f"{box['z'][0]} {box['z'][1]} zlo zhi\n\nAtoms # sphere\n\n")
        f.write("\n".join(out_atoms) + "\n\nVelocities\n\n")
        f.write("\n".join(" ".join(repr(c) if isinstance(c, float) else str(c) for c in v) for v in out_vels) + "\n")


if __name__ == "__main__":
    main()
