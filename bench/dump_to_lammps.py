#!/usr/bin/python3
"""Writes the last complete frame of a plugflow dump.h5 as a LAMMPS data file
(atom_style sphere, with Velocities), so that plugflow and LAMMPS can run the
same state side by side. Frozen grains get type 2, mobile ones type 1.

  bench/dump_to_lammps.py RUN_DIR/dump.h5 OUT.data
"""
import math
import sys

import h5py
import numpy as np


def main(dump, out):
    with h5py.File(dump, "r", swmr=True) as f:
        g = f["particles/grains"]
        frames = min(len(g[e]["step"]) for e in ("position", "velocity", "omega", "id", "image", "frozen"))
        k = frames - 1
        pos = g["position/value"][k]
        vel = g["velocity/value"][k]
        omega = g["omega/value"][k]
        ids = g["id/value"][k]
        image = g["image/value"][k]
        frozen = g["frozen/value"][k].astype(bool)
        lx, ly = (float(x) for x in g["box/edges"][:2])
        step = int(g["position/step"][k])
    order = np.argsort(ids)
    density = 6.0 / math.pi  # d = 1, m = 1
    zlo = math.floor(pos[:, 2].min()) - 5.0
    zhi = math.ceil(pos[:, 2].max()) + 50.0
    with open(out, "w") as o:
        o.write(f"plugflow {dump} step {step}\n\n{len(ids)} atoms\n2 atom types\n\n")
        o.write(f"0 {lx!r} xlo xhi\n0 {ly!r} ylo yhi\n{zlo!r} {zhi!r} zlo zhi\n\nAtoms # sphere\n\n")
        for i in order:
            t = 2 if frozen[i] else 1
            o.write(f"{ids[i]} {t} 1 {density!r} {pos[i,0]!r} {pos[i,1]!r} {pos[i,2]!r} {image[i,0]} {image[i,1]} 0\n")
        o.write("\nVelocities\n\n")
        for i in order:
            v = (0.0, 0.0, 0.0) if frozen[i] else vel[i]
            w = (0.0, 0.0, 0.0) if frozen[i] else omega[i]
            o.write(f"{ids[i]} {v[0]!r} {v[1]!r} {v[2]!r} {w[0]!r} {w[1]!r} {w[2]!r}\n")
    print(f"{out}: {len(ids)} grains ({int(frozen.sum())} frozen) from step {step}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
