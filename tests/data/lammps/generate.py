#!/usr/bin/python3
"""Generate the LAMMPS reference cases for plugflow (data.lmp, in.lmp, scene.toml).

Every number that both LAMMPS and plugflow read is written with repr()
(shortest round-trip form) or '%.17g', so both codes parse bit-identical
doubles.  Random numbers come from Python's random.Random (Mersenne twister,
stable across Python versions) with fixed seeds, so re-running this script
reproduces the files byte for byte.

Usage:  /usr/bin/python3 generate.py [case ...]     (default: all cases)
Then run regenerate.sh (or lmp -in in.lmp in each folder) to get ref.dump.
"""

import math
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

DIAMETER = 1.0
DENSITY = 6.0 / math.pi          # mass = 1 (LAMMPS gets 0.9999999999999999, see README)

KN = 200000.0
KT = KN * 2.0 / 7.0              # what LAMMPS computes for kt = NULL: 57142.857142857145
GAMMA_N = 50.0
MU = 0.5
DT = 1e-4
SKIN = 0.1
ZLO, ZHI = -5.0, 50.0


def fmt(x):
    """Round-trip exact text for a float (or int)."""
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def g17(x):
    return "%.17g" % x


def gravity_vector(angle_deg):
    """Gravity direction (sin, 0, -cos) as plugflow computes it from angle_deg."""
    t = math.radians(angle_deg)            # angle_deg * (pi/180)
    t2 = angle_deg * math.pi / 180.0       # (angle_deg*pi)/180: check both groupings agree
    s, c = math.sin(t), math.cos(t)
    if (math.sin(t2), math.cos(t2)) != (s, c):
        raise SystemExit("angle %r: sin/cos depend on how degrees are converted" % angle_deg)
    if math.sqrt(s * s + c * c) != 1.0:
        # LAMMPS fix gravity 'vector' divides by the length; only a length of
        # exactly 1.0 leaves the components bit-identical.
        raise SystemExit("angle %r: |(sin,0,-cos)| != 1.0 in double" % angle_deg)
    return s, 0.0, -c


class Grain:
    def __init__(self, gid, gtype, x, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0),
                 diameter=DIAMETER, density=DENSITY):
        self.id, self.type = gid, gtype
        self.diameter, self.density = diameter, density
        self.x, self.v, self.w = tuple(x), tuple(v), tuple(w)


def min_image_dist(a, b, lx, ly):
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    dz = a[2] - b[2]
    dx -= lx * round(dx / lx)
    dy -= ly * round(dy / ly)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def check_no_overlap(grains, lx, ly, name):
    for i in range(len(grains)):
        gi = grains[i]
        assert 0.0 <= gi.x[0] < lx and 0.0 <= gi.x[1] < ly, (name, gi.id, gi.x)
        assert ZLO < gi.x[2] < ZHI
        for j in range(i + 1, len(grains)):
            gj = grains[j]
            r = min_image_dist(gi.x, gj.x, lx, ly)
            if r <= 0.5 * (gi.diameter + gj.diameter):
                if gi.type == 2 and gj.type == 2:
                    continue      # base-base pairs are excluded from the force loop
                raise SystemExit("%s: grains %d and %d overlap (r=%r)" % (name, gi.id, gj.id, r))


class Case:
    def __init__(self, name, title, lx, ly, grains, steps, every,
                 angle_deg=0.0, g=0.0, gamma_t=0.0, notes=""):
        self.name, self.title = name, title
        self.lx, self.ly = lx, ly
        self.grains = grains
        self.steps, self.every = steps, every
        self.angle_deg, self.g = angle_deg, g
        self.gamma_t = gamma_t
        self.notes = notes
        self.has_base = any(gr.type == 2 for gr in grains)

    # ---------------------------------------------------------------- files
    def data_lmp(self):
        out = []
        out.append("LAMMPS data file: plugflow reference case %s (written by generate.py)" % self.name)
        out.append("")
        out.append("%d atoms" % len(self.grains))
        out.append("2 atom types")
        out.append("")
        out.append("%s %s xlo xhi" % (fmt(0.0), fmt(self.lx)))
        out.append("%s %s ylo yhi" % (fmt(0.0), fmt(self.ly)))
        out.append("%s %s zlo zhi" % (fmt(ZLO), fmt(ZHI)))
        out.append("")
        out.append("Atoms # sphere")
        out.append("")
        for gr in self.grains:
            out.append("%d %d %s %s %s %s %s 0 0 0" % (
                gr.id, gr.type, fmt(gr.diameter), fmt(gr.density),
                fmt(gr.x[0]), fmt(gr.x[1]), fmt(gr.x[2])))
        out.append("")
        out.append("Velocities")
        out.append("")
        for gr in self.grains:
            out.append("%d %s %s %s %s %s %s" % ((gr.id,) + tuple(fmt(c) for c in gr.v + gr.w)))
        out.append("")
        return "\n".join(out)

    def in_lmp(self):
        if self.gamma_t == 0.0:
            pair = "gran/hooke/history %s NULL %s NULL %s 0" % (g17(KN), g17(GAMMA_N), g17(MU))
        else:
            pair = "gran/hooke/history %s NULL %s %s %s 1" % (g17(KN), g17(GAMMA_N),
                                                             g17(self.gamma_t), g17(MU))
        L = []
        L.append("# plugflow reference case %s: %s" % (self.name, self.title))
        L.append("# written by generate.py -- edit generate.py, not this file")
        L.append("units           lj")
        L.append("atom_style      sphere")
        L.append("dimension       3")
        L.append("boundary        p p f")
        L.append("comm_modify     vel yes")
        L.append("newton          off")
        L.append("read_data       data.lmp")
        L.append("neighbor        %s bin" % fmt(SKIN))
        L.append("neigh_modify    delay 0 every 1 check yes exclude type 2 2")
        L.append("pair_style      %s" % pair)
        L.append("pair_coeff      * *")
        L.append("group           mobile type 1")
        L.append("group           base type 2")
        L.append("fix             1 mobile nve/sphere")
        if self.has_base:
            L.append("fix             2 base freeze")
        if self.g != 0.0:
            gx, gy, gz = gravity_vector(self.angle_deg)
            L.append("# angle_deg = %s: (sin, 0, -cos) computed in Python" % fmt(self.angle_deg))
            L.append("fix             3 mobile gravity %s vector %s %s %s" % (
                g17(self.g), g17(gx), g17(gy), g17(gz)))
        L.append("timestep        %s" % fmt(DT))
        L.append("thermo          1000")
        L.append("dump            1 all custom %d ref.dump id type xu yu zu vx vy vz "
                 "omegax omegay omegaz fx fy fz" % self.every)
        L.append("dump_modify     1 format float %.17g sort id")
        L.append("run             %d" % self.steps)
        L.append("")
        return "\n".join(L)

    def scene_toml(self):
        L = []
        L.append("# plugflow scene for LAMMPS reference case %s (written by generate.py)" % self.name)
        L.append("# %s" % self.title)
        L.append("# Reference trajectory: ref.dump (LAMMPS, in.lmp); compare frame by frame.")
        L.append("")
        L.append("[initial]")
        L.append('lammps_data = "data.lmp"')
        L.append("frozen_types = %s" % ("[2]" if self.has_base else "[]"))
        L.append("")
        L.append("[gravity]")
        L.append("angle_deg = %s" % fmt(self.angle_deg))
        L.append("g = %s" % fmt(self.g))
        L.append("")
        L.append("[contact]")
        L.append("kn = %s" % fmt(KN))
        L.append("kt = %s" % fmt(KT))
        L.append("gamma_n = %s" % fmt(GAMMA_N))
        L.append("gamma_t = %s" % fmt(self.gamma_t))
        L.append("mu = %s" % fmt(MU))
        L.append("")
        L.append("[run]")
        L.append("dt = %s" % fmt(DT))
        L.append("steps = %d" % self.steps)
        L.append("")
        L.append("[neighbour]")
        L.append("skin = %s" % fmt(SKIN))
        L.append("")
        L.append("[output]")
        L.append("dump_every = %d" % self.every)
        L.append("thermo_every = 1000")
        L.append("")
        return "\n".join(L)

    def write(self):
        check_no_overlap(self.grains, self.lx, self.ly, self.name)
        d = os.path.join(HERE, self.name)
        os.makedirs(d, exist_ok=True)
        for fname, text in (("data.lmp", self.data_lmp()),
                            ("in.lmp", self.in_lmp()),
                            ("scene.toml", self.scene_toml())):
            with open(os.path.join(d, fname), "w") as fh:
                fh.write(text)


# -------------------------------------------------------------------- cases

def pair_geometry():
    """Two grains, relative velocity (1,0,0), impact parameter 0.4 along
    f = (0, 0.8, 0.6); contact starts about 20 steps before step 1000 so that
    the dump frame at step 1000 is inside the contact."""
    b = 0.4
    f = (0.0, 0.8, 0.6)
    t_contact = 0.09805                  # tau: half-way between steps 980 and 981
    s = math.sqrt(1.0 - b * b) + t_contact * 1.0
    x1 = (4.0, 4.7, 4.8)
    x2 = (x1[0] + s, x1[1] + b * f[1], x1[2] + b * f[2])
    v1 = (0.6, 0.05, -0.02)              # common drift (0, 0.05, -0.02) on both
    v2 = (-0.4, 0.05, -0.02)
    w1 = (1.17, -1.56, 2.34)
    w2 = (-1.95, 0.78, 1.56)
    return [Grain(1, 1, x1, v1, w1), Grain(2, 1, x2, v2, w2)]


def case_pair_oblique():
    return Case("pair_oblique",
                "oblique spinning pair, no gravity, gamma_t = 0, sliding contact",
                10.0, 10.0, pair_geometry(), steps=10000, every=1000)


def case_pair_oblique_damped():
    return Case("pair_oblique_damped",
                "as pair_oblique with tangential damping gamma_t = 25 (dampflag 1)",
                10.0, 10.0, pair_geometry(), steps=10000, every=1000, gamma_t=25.0)


def case_pair_head_on():
    # separation 1.03815, approach speed 1: contact starts half-way between
    # steps 381 and 382 and lasts ~50 steps, so the frame at step 400 is
    # inside the contact.
    x1 = (4.480925, 5.0, 5.0)
    x2 = (5.519075, 5.0, 5.0)
    grains = [Grain(1, 1, x1, (0.5, 0.0, 0.0)), Grain(2, 1, x2, (-0.5, 0.0, 0.0))]
    return Case("pair_head_on",
                "head-on pair along x, relative speed 1, no spin, no gravity",
                10.0, 10.0, grains, steps=2000, every=200)


def case_base_roll():
    rng = random.Random(20050401)
    grains = []
    gid = 1
    # Mobile grain first (id 1), in the groove between the base rows at
    # y = 4.2 and 5.2, a little above the saddle height (0.866), moving
    # along +x.  With e_n = 0.88 it saltates: four impacts of ~70 steps
    # (at steps ~2000, 6500, 12200, 17500), three of them with base grains
    # of the x = 0.2 column across the periodic boundary, the last one after
    # it has itself crossed x = 10.  (Starting at z = 1.6 gives only one or
    # two impacts in 2 tau: the bounces are too high to settle into rolling.)
    grains.append(Grain(gid, 1, (9.1, 4.68, 0.9), (0.9, 0.0, 0.0)))
    gid += 1
    for j in range(10):
        for i in range(10):
            z = rng.uniform(-0.05, 0.05)
            grains.append(Grain(gid, 2, (i + 0.2, j + 0.2, z)))
            gid += 1
    return Case("base_roll",
                "one grain bouncing then rolling/sliding on a frozen rough base, "
                "theta = 22 deg, crossing the periodic boundary in x",
                10.0, 10.0, grains, steps=20000, every=2000, angle_deg=22.0, g=1.0)


def case_pile_periodic():
    rng = random.Random(20011024)
    L = 4.5
    a = L / 4.0                       # 1.125
    grains = []
    gid = 1
    x0 = 0.2
    # Base: 4 x 4 square lattice of spacing a with random z jitter.
    base_xy = [((x0 + 0.5 * a + i * a) % L, (x0 + 0.5 * a + j * a) % L)
               for j in range(4) for i in range(4)]
    base = [(x, y, rng.uniform(-0.1, 0.1)) for (x, y) in base_xy]
    # Mobile grains: staggered jittered lattice columns (layer k offset by
    # (k%2)*a/2 in x and y; x0 = 0.2 puts columns across x = 0 and y = 0),
    # deposited one by one: each sits a random clearance of 0.005..0.03 above
    # the grains already placed (base included), so the pile is loose but
    # close to contact and collisions start within ~0.1 tau.
    placed = list(base)
    layers = []
    for k in range(4):
        off = (k % 2) * 0.5 * a
        for j in range(4):
            for i in range(4):
                layers.append((k, x0 + off + i * a, x0 + off + j * a))
    drop = set(rng.sample(range(48, 64), 4))      # 60 = 64 - 4 from the top layer
    for n, (k, x, y) in enumerate(layers):
        if n in drop:
            continue
        x = (x + rng.uniform(-0.03, 0.03)) % L
        y = (y + rng.uniform(-0.03, 0.03)) % L
        z = 0.5
        for (px, py, pz) in placed:
            dx = x - px
            dy = y - py
            dx -= L * round(dx / L)
            dy -= L * round(dy / L)
            h2 = dx * dx + dy * dy
            if h2 < 1.0:
                z = max(z, pz + math.sqrt(1.0 - h2))
        z += rng.uniform(0.005, 0.03)
        placed.append((x, y, z))
        vel = tuple(rng.uniform(-0.2, 0.2) for _ in range(3))
        spin = tuple(rng.uniform(-0.5, 0.5) for _ in range(3))
        grains.append(Grain(gid, 1, (x, y, z), vel, spin))
        gid += 1
    for p in base:
        grains.append(Grain(gid, 2, p))
        gid += 1
    return Case("pile_periodic",
                "60 grains falling onto a frozen 4x4 base in a 4.5 x 4.5 periodic box, "
                "theta = 20 deg",
                L, L, grains, steps=5000, every=500, angle_deg=20.0, g=1.0)


CASES = {
    "pair_oblique": case_pair_oblique,
    "pair_oblique_damped": case_pair_oblique_damped,
    "pair_head_on": case_pair_head_on,
    "base_roll": case_base_roll,
    "pile_periodic": case_pile_periodic,
}


def main(argv):
    names = argv[1:] or list(CASES)
    for name in names:
        case = CASES[name]()
        case.write()
        print("wrote %s: %d grains, %d steps, dump every %d" % (
            name, len(case.grains), case.steps, case.every))


if __name__ == "__main__":
    main(sys.argv)
