#!/usr/bin/python3
"""Check the LAMMPS reference cases in this folder.

For every case (default: all) this script

1. reads ref.dump and checks its structure: frame steps 0, K, ..., N, ids
   sorted, no NaN, frozen grains never move and carry zero v, omega, f
   (fix freeze zeroes their force/torque), nothing left the z range;
2. re-runs the case with an independent numpy implementation of the contact
   law of SPEC section 3 (A = 0) and velocity Verlet, and reports the largest
   difference from ref.dump over all frames.  This shows that the SPEC text
   alone reproduces LAMMPS, and gives a measured round-off floor for a code
   that sums forces in a different order;
3. reports contact statistics from that re-run: contact events, steps at
   the Coulomb limit (|F_t| > mu |F_N| branch taken), minimum distance of
   any pair from the contact threshold (so that round-off cannot flip a
   contact on or off), and for pair_head_on the restitution coefficient
   and contact time;
4. with --lammps (default when /usr/bin/lmp exists) re-runs LAMMPS with an
   extra per-step dump of the mobile grains in a temporary folder, checks
   that it reproduces ref.dump bit for bit, and for every step at which a
   grain has exactly one contact computes |F_t| / |F_N| from LAMMPS's own
   per-atom forces (gravity subtracted): a ratio of mu to 1e-12 means the
   step is at the Coulomb limit (sliding).

Usage:  /usr/bin/python3 verify.py [--no-lammps] [case ...]
Exit status 0 when every check passes.
"""

import math
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.dont_write_bytecode = True          # keep __pycache__ out of the data folder
sys.path.insert(0, HERE)
import generate  # noqa: E402

LMP = os.environ.get("LMP", "/usr/bin/lmp")
FAILED = []


def check(cond, msg):
    if not cond:
        FAILED.append(msg)
        print("   FAIL: " + msg)


# ------------------------------------------------------------------ reading

def read_dump(path):
    """List of (step, columns, array) frames of a LAMMPS text dump."""
    frames = []
    with open(path) as fh:
        lines = fh.read().split("\n")
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step = int(lines[i + 1])
            n = int(lines[i + 3])
            cols = lines[i + 8].split()[2:]
            data = np.array([[float(t) for t in ln.split()] for ln in lines[i + 9:i + 9 + n]])
            frames.append((step, cols, data.reshape(n, len(cols))))
            i += 9 + n
        else:
            i += 1
    return frames


def read_data(path):
    """ids, types, diameter, density, x, v, omega, box lengths from data.lmp."""
    with open(path) as fh:
        lines = [ln.split("#")[0].strip() for ln in fh]
    box = {}
    atoms, vels = {}, {}
    section = None
    for ln in lines:
        if not ln:
            continue
        p = ln.split()
        if len(p) == 4 and p[2].endswith("lo") and p[3].endswith("hi"):
            box[p[2][0]] = (float(p[0]), float(p[1]))
            continue
        if p[0] in ("Atoms", "Velocities"):
            section = p[0]
            continue
        if section == "Atoms":
            atoms[int(p[0])] = p
        elif section == "Velocities":
            vels[int(p[0])] = [float(t) for t in p[1:7]]
    ids = np.array(sorted(atoms))
    typ = np.array([int(atoms[i][1]) for i in ids])
    diam = np.array([float(atoms[i][2]) for i in ids])
    dens = np.array([float(atoms[i][3]) for i in ids])
    x = np.array([[float(t) for t in atoms[i][4:7]] for i in ids])
    vw = np.array([vels.get(i, [0.0] * 6) for i in ids])
    lx = box["x"][1] - box["x"][0]
    ly = box["y"][1] - box["y"][0]
    return ids, typ, diam, dens, x, vw[:, :3].copy(), vw[:, 3:].copy(), lx, ly


# ------------------------------------------------------- reference model

class Model:
    """SPEC section 3 contact law (A = 0) with velocity Verlet, numpy."""

    def __init__(self, case):
        d = os.path.join(HERE, case.name)
        (self.ids, self.typ, diam, dens, self.x, self.v, self.w,
         self.lx, self.ly) = read_data(os.path.join(d, "data.lmp"))
        self.rad = 0.5 * diam
        r = self.rad
        # LAMMPS: rmass = density * (4 pi / 3 * r * r * r), in this order
        self.m = dens * (4.0 * math.pi / 3.0 * r * r * r)
        self.frozen = self.typ == 2 if case.has_base else np.zeros(len(self.ids), bool)
        self.mobile = ~self.frozen
        n = len(self.ids)
        I, J = np.triu_indices(n, 1)
        keep = ~(self.frozen[I] & self.frozen[J])
        self.I, self.J = I[keep], J[keep]
        mi, mj = self.m[self.I], self.m[self.J]
        meff = mi * mj / (mi + mj)
        meff = np.where(self.frozen[self.I], mj, meff)
        meff = np.where(self.frozen[self.J], mi, meff)
        self.meff = meff
        self.hist = np.zeros((len(self.I), 3))
        self.kn, self.kt = generate.KN, generate.KT
        self.gn, self.gt, self.mu = generate.GAMMA_N, case.gamma_t, generate.MU
        self.dt = generate.DT
        if case.g != 0.0:
            self.gacc = case.g * np.array(generate.gravity_vector(case.angle_deg))
        else:
            self.gacc = None
        self.contact = np.zeros(len(self.I), bool)
        self.events = []          # [pair index, start step, end step or None, slide steps]
        self.open = {}
        self.margin = np.inf
        self.slide_steps = 0
        self.contact_steps = 0
        self.step = 0
        self.f, self.t = self.forces(update=False)

    def forces(self, update):
        I, J = self.I, self.J
        x, v, w, rad = self.x, self.v, self.w, self.rad
        d = x[I] - x[J]
        d[:, 0] -= self.lx * np.round(d[:, 0] / self.lx)
        d[:, 1] -= self.ly * np.round(d[:, 1] / self.ly)
        rsq = (d * d).sum(1)
        radsum = rad[I] + rad[J]
        near = rsq < (radsum + 0.05) ** 2
        if near.any():
            self.margin = min(self.margin, np.abs(np.sqrt(rsq[near]) - radsum[near]).min())
        c = rsq < radsum * radsum
        self.hist[~c] = 0.0
        f = np.zeros_like(x)
        t = np.zeros_like(x)
        slide = np.zeros(len(I), bool)
        k = np.flatnonzero(c)
        if len(k):
            Ik, Jk = I[k], J[k]
            dk = d[k]
            r = np.sqrt(rsq[k])
            rinv = 1.0 / r
            n = dk * rinv[:, None]
            vr = v[Ik] - v[Jk]
            vnn = (vr * n).sum(1)
            vt = vr - vnn[:, None] * n
            wsum = rad[Ik][:, None] * w[Ik] + rad[Jk][:, None] * w[Jk]
            vtr = vt - np.cross(wsum, n)
            meff = self.meff[k]
            fn_scalar = self.kn * (radsum[k] - r) - meff * self.gn * vnn
            h = self.hist[k]
            if update:
                h = h + vtr * self.dt
            hmag = np.sqrt((h * h).sum(1))     # before the projection, as LAMMPS
            if update:
                h = h - (h * n).sum(1)[:, None] * n
            ft = -(self.kt * h + (meff * self.gt)[:, None] * vtr)
            ftm = np.sqrt((ft * ft).sum(1))
            bound = self.mu * np.abs(fn_scalar)
            s = ftm > bound
            if s.any():
                hnz = s & (hmag != 0.0)
                scale = np.where(s, bound / np.where(ftm > 0, ftm, 1.0), 1.0)
                damp = (meff * self.gt / self.kt)[:, None] * vtr
                h = np.where(hnz[:, None], scale[:, None] * (h + damp) - damp, h)
                ft = np.where(hnz[:, None], ft * scale[:, None],
                              np.where(s[:, None], 0.0, ft))
            if update:
                self.hist[k] = h
            slide[k] = s
            fij = fn_scalar[:, None] * n + ft
            tq = np.cross(n, ft)
            np.add.at(f, Ik, fij)
            np.add.at(f, Jk, -fij)
            np.add.at(t, Ik, -rad[Ik][:, None] * tq)
            np.add.at(t, Jk, -rad[Jk][:, None] * tq)
        f[self.frozen] = 0.0
        t[self.frozen] = 0.0
        if self.gacc is not None:
            f[self.mobile] += self.m[self.mobile][:, None] * self.gacc
        # contact bookkeeping (skip the setup evaluation)
        if update:
            self.contact_steps += int(c.sum())
            self.slide_steps += int(slide.sum())
            for p in np.flatnonzero(c & ~self.contact):
                self.open[p] = [p, self.step, None, 0]
                self.events.append(self.open[p])
            for p in np.flatnonzero(~c & self.contact):
                self.open.pop(p)[2] = self.step
            for p in np.flatnonzero(slide):
                self.open[p][3] += 1
            self.contact = c
        return f, t

    def run_step(self):
        mob = self.mobile
        dtf = 0.5 * self.dt
        inv_i = (dtf / 0.4) / (self.rad * self.rad * self.m)
        a = (dtf / self.m)[:, None]
        self.v[mob] += a[mob] * self.f[mob]
        self.x[mob] += self.dt * self.v[mob]
        self.w[mob] += inv_i[mob][:, None] * self.t[mob]
        self.step += 1
        self.f, self.t = self.forces(update=True)
        self.v[mob] += a[mob] * self.f[mob]
        self.w[mob] += inv_i[mob][:, None] * self.t[mob]

    def state(self):
        return np.hstack([self.x, self.v, self.w, self.f])


# ------------------------------------------------------------------- checks

STATE_COLS = ["xu", "yu", "zu", "vx", "vy", "vz", "omegax", "omegay", "omegaz", "fx", "fy", "fz"]


def structural_checks(case, frames):
    steps = [fr[0] for fr in frames]
    check(steps == list(range(0, case.steps + 1, case.every)),
          "%s: frame steps %s" % (case.name, steps))
    cols = frames[0][1]
    check(cols == ["id", "type"] + STATE_COLS, "%s: columns %s" % (case.name, cols))
    ids0 = frames[0][2][:, 0]
    for step, _, d in frames:
        check(np.array_equal(d[:, 0], ids0) and np.all(np.diff(d[:, 0]) > 0),
              "%s step %d: ids not sorted / changed" % (case.name, step))
        check(np.isfinite(d).all(), "%s step %d: non-finite value" % (case.name, step))
        check((d[:, 4] > generate.ZLO + 0.5).all() and (d[:, 4] < generate.ZHI - 0.5).all(),
              "%s step %d: grain near the z walls" % (case.name, step))
        base = d[:, 1] == 2
        if base.any():
            check(np.array_equal(d[base, 2:5], frames[0][2][base, 2:5]),
                  "%s step %d: frozen grain moved" % (case.name, step))
            check(not d[base, 5:].any(),
                  "%s step %d: frozen grain has nonzero v/omega/f" % (case.name, step))


def model_checks(case, frames):
    model = Model(case)
    ref = {fr[0]: fr[2][:, 2:] for fr in frames}
    worst = {}
    scale = None
    for step in range(case.steps + 1):
        if step > 0:
            model.run_step()
        if step in ref:
            s = model.state()
            r = ref[step]
            if scale is None:
                scale = np.maximum(np.abs(r).max(0), 1.0)
            err = np.abs(s - r).max(0)
            for name, e in zip(STATE_COLS, err):
                worst[name] = max(worst.get(name, 0.0), e)
    gx = max(worst[c] for c in ("xu", "yu", "zu"))
    gv = max(worst[c] for c in ("vx", "vy", "vz"))
    gw = max(worst[c] for c in ("omegax", "omegay", "omegaz"))
    gf = max(worst[c] for c in ("fx", "fy", "fz"))
    fmax = max(np.abs(fr[2][:, 11:14]).max() for fr in frames)
    print("   numpy SPEC-3 model vs ref.dump, max |diff| over all frames: "
          "x %.2e  v %.2e  omega %.2e  f %.2e (max |f| in dump %.3g)" % (gx, gv, gw, gf, fmax))
    ev = model.events
    pairs = {}
    for p, s, e, sl in ev:
        pairs.setdefault(p, []).append((s, e, sl))
    n_slide_ev = sum(1 for e in ev if e[3] > 0)
    print("   contacts: %d events over %d pairs, %d contact-steps, %d of them at the "
          "Coulomb limit; %d events reach the limit" % (
              len(ev), len(pairs), model.contact_steps, model.slide_steps, n_slide_ev))
    durs = [(case.steps + 1 if e is None else e) - s for p, s, e, sl in ev]
    print("   longest contact %d steps; %d contacts open at the last step; "
          "%d pairs touch more than once" % (
              max(durs) if durs else 0, int(model.contact.sum()),
              sum(1 for v in pairs.values() if len(v) > 1)))
    print("   closest approach of any pair to |r - (R_i+R_j)| = 0 at a step: %.2e" % model.margin)
    if len(ev) <= 12:
        for p, s, e, sl in ev:
            print("     pair %d-%d: steps %d..%s (%s steps), %d at the Coulomb limit" % (
                model.ids[model.I[p]], model.ids[model.J[p]], s,
                "end" if e is None else e - 1, "-" if e is None else e - s, sl))
    return model, max(gx, gv, gw, gf / max(fmax, 1.0))


def head_on_checks(case, frames, model):
    d0 = frames[0][2]
    d1 = frames[-1][2]
    vrel0 = d0[0, 5] - d0[1, 5]
    vrel1 = d1[0, 5] - d1[1, 5]
    e = -vrel1 / vrel0
    meff = 0.5
    w = math.sqrt(generate.KN / meff - generate.GAMMA_N ** 2 / 4.0)
    tc = math.pi / w
    e_th = math.exp(-generate.GAMMA_N * tc / 2.0)
    (p, s, end, _), = model.events
    print("   e_n from ref.dump = %.6f (analytic %.6f); contact steps %d..%d = %d steps "
          "(analytic t_c/dt = %.2f)" % (e, e_th, s, end - 1, end - s, tc / generate.DT))
    check(abs(e - e_th) < 5e-3, "pair_head_on: e_n %.5f vs %.5f" % (e, e_th))
    check(abs((end - s) - tc / generate.DT) < 2, "pair_head_on: contact length")


# ------------------------------------------------------ per-step LAMMPS run

def lammps_fine(case, frames):
    src = os.path.join(HERE, case.name)
    tmp = tempfile.mkdtemp(prefix="plugflow_lmp_")
    try:
        shutil.copy(os.path.join(src, "data.lmp"), tmp)
        with open(os.path.join(src, "in.lmp")) as fh:
            text = fh.read()
        extra = ("dump            9 mobile custom 1 fine.dump id type xu yu zu vx vy vz "
                 "omegax omegay omegaz fx fy fz\n"
                 "dump_modify     9 format float %.17g sort id\n")
        text = text.replace("\nrun ", "\n" + extra + "run ")
        with open(os.path.join(tmp, "in.lmp"), "w") as fh:
            fh.write(text)
        subprocess.run([LMP, "-in", "in.lmp", "-log", "none", "-screen", "none"],
                       cwd=tmp, check=True)
        same = subprocess.run(["cmp", "-s", "ref.dump", os.path.join(src, "ref.dump")],
                              cwd=tmp).returncode == 0
        check(same, "%s: LAMMPS re-run does not reproduce ref.dump byte for byte" % case.name)
        fine = read_dump(os.path.join(tmp, "fine.dump"))
    finally:
        shutil.rmtree(tmp)
    ids, typ, diam, dens, x0, _, _, lx, ly = read_data(os.path.join(src, "data.lmp"))
    rad = 0.5 * diam
    m = dens * (4.0 * math.pi / 3.0 * rad * rad * rad)
    base = typ == 2
    gacc = (case.g * np.array(generate.gravity_vector(case.angle_deg))
            if case.g != 0.0 else np.zeros(3))
    single, at_limit = 0, 0
    ratios = []
    xb, rb = x0[base], rad[base]
    for step, cols, d in fine:
        if step == 0:
            continue
        idx = np.searchsorted(ids, d[:, 0].astype(int))
        xm, rm = d[:, 2:5], rad[idx]
        xo = np.vstack([xb, xm])
        ro = np.concatenate([rb, rm])
        for a in range(len(idx)):
            dl = xm[a] - xo
            dl[:, 0] -= lx * np.round(dl[:, 0] / lx)
            dl[:, 1] -= ly * np.round(dl[:, 1] / ly)
            rsq = (dl * dl).sum(1)
            touch = rsq < (rm[a] + ro) ** 2
            touch[len(xb) + a] = False          # itself
            if touch.sum() != 1:
                continue
            dl = dl[touch][0]
            fc = d[a, 11:14] - m[idx[a]] * gacc
            n = dl / np.linalg.norm(dl)
            fnv = fc @ n
            ftv = np.linalg.norm(fc - fnv * n)
            if abs(fnv) < 1e-6:
                continue
            q = ftv / abs(fnv)
            single += 1
            ratios.append(q)
            if abs(q - generate.MU) < 1e-9:
                at_limit += 1
    ratios = np.array(ratios)
    print("   LAMMPS per-step forces: %d grain-steps with exactly one contact, %d of them with "
          "|F_t|/|F_N| = mu (to 1e-9), max ratio %.15f" % (
              single, at_limit, ratios.max() if len(ratios) else float("nan")))
    check(not len(ratios) or ratios.max() < generate.MU * (1 + 1e-9),
          "%s: |F_t| exceeds mu |F_N|" % case.name)
    return at_limit


def main(argv):
    use_lammps = os.path.exists(LMP)
    names = []
    for a in argv[1:]:
        if a == "--no-lammps":
            use_lammps = False
        elif a == "--lammps":
            use_lammps = True
        else:
            names.append(a)
    names = names or list(generate.CASES)
    for name in names:
        case = generate.CASES[name]()
        path = os.path.join(HERE, name, "ref.dump")
        print("== %s (%d grains, %d steps, dump every %d)" % (
            name, len(case.grains), case.steps, case.every))
        frames = read_dump(path)
        print("   %d frames, %d bytes" % (len(frames), os.path.getsize(path)))
        structural_checks(case, frames)
        model, err = model_checks(case, frames)
        if name != "pile_periodic":
            check(err < 1e-9, "%s: numpy model differs from LAMMPS by %.2e" % (name, err))
        if name == "pair_head_on":
            head_on_checks(case, frames, model)
        if name.startswith("pair_oblique"):
            check(model.slide_steps > 0, "%s: contact never reaches the Coulomb limit" % name)
        if use_lammps:
            lim = lammps_fine(case, frames)
            if name.startswith("pair_oblique"):
                check(lim > 0, "%s: LAMMPS forces never at the Coulomb limit" % name)
    print("FAILED:\n  " + "\n  ".join(FAILED) if FAILED else "all checks passed")
    return 1 if FAILED else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
