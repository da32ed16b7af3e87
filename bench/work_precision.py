#!/usr/bin/python3
"""Work-precision of the time step (issue 5), run by bench/work_precision.sh.

For each dt: run time per tau of the short chute run (bench/scenes/wp_chute.toml,
the same simulated time at every dt), and the error of
  (a) e_n and t_c of a head-on collision against the closed form (build/bench/head_on),
  (b) the energy budget over the flowing run: R = W_gravity - D_normal - D_friction
      - dKE - dU_springs, relative to W_gravity (velocity Verlet's discrete spring
      work differs from the spring energy by O(dt^2); the engine's own
      budget_residual is the discrete identity and stays at round-off at any dt),
  (c) v_x(z) and phi(z) from `plugflow-analyze profiles --from T/2 --to T` against
      the dt = 2.5e-5 reference, beside the noise floor: the reference rerun with
      one grain's vx changed by 1e-9 (chaos makes the profiles of two runs differ
      by noise however small the step).

  bench/work_precision.py BUILD_DIR OUT_TXT OUT_PNG [--time T] [--dts DT,...] [--work DIR]
"""
import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def sh(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def chute_run(build, work, name, state, dt, t_end):
    d = os.path.join(work, name)
    os.makedirs(d, exist_ok=True)
    shutil.copy(state, os.path.join(d, "state.lmp"))
    scene = open(os.path.join(ROOT, "bench/scenes/wp_chute.toml")).read()
    steps = round(t_end / dt)
    dump_every = max(1, round(0.025 / dt))
    thermo_every = max(1, round(0.005 / dt))
    scene = re.sub(r"(?m)^dt = .*$", f"dt = {dt!r}", scene)
    scene = re.sub(r"(?m)^steps = .*$", f"steps = {steps}", scene)
    scene = re.sub(r"(?m)^dump_every = .*$", f"dump_every = {dump_every}", scene)
    scene = re.sub(r"(?m)^thermo_every = .*$", f"thermo_every = {thermo_every}", scene)
    open(os.path.join(d, "scene.toml"), "w").write(scene)
    out = os.path.join(d, "run")
    cpu0, wall0 = child_cpu(), time.time()
    p = subprocess.run([f"{build}/plugflow", "run", os.path.join(d, "scene.toml"), "-o", out, "--overwrite",
                        "--force", "--threads", "2"], capture_output=True, text=True)
    cpu, wall = child_cpu() - cpu0, time.time() - wall0
    if p.returncode != 0:
        return {"dt": dt, "failed": p.stderr.strip().splitlines()[-1] if p.stderr else f"exit {p.returncode}"}
    done = [l for l in open(os.path.join(out, "log.txt")) if l.startswith("done:")][-1]
    loop_s = float(done.split()[4])
    o = h5py.File(os.path.join(out, "dump.h5"), "r", swmr=True)["observables"]
    v = lambda k: o[k]["value"][:]
    d0 = lambda k: v(k)[-1] - v(k)[0]
    ke = v("kinetic_translational") + v("kinetic_rotational")
    wg = d0("work_gravity")
    resid = wg - d0("dissipation_normal") - d0("dissipation_friction") - (ke[-1] - ke[0]) \
        - d0("energy_normal_spring") - d0("energy_tangential_spring")
    prof = json.loads(sh([f"{build}/plugflow-analyze", "profiles", out, "--from", repr(t_end / 2), "--to",
                          repr(t_end), "--json"]).stdout)
    c = prof["columns"]
    return {"dt": dt, "steps": steps, "loop_s": loop_s, "wall_s": wall, "cpu_s": cpu,
            "wall_per_tau": loop_s / t_end, "cpu_per_tau": cpu / t_end,
            "budget_rel": resid / wg, "engine_residual": float(v("budget_residual")[-1]), "work_gravity": wg,
            "z": np.array(c["z"], float), "phi": np.array([np.nan if x is None else x for x in c["phi"]], float),
            "vx": np.array([np.nan if x is None else x for x in c["vx"]], float)}


def profile_error(run, ref):
    """RMS difference over the bins of the body (reference phi > 0.3), v_x
    relative to the RMS reference velocity, phi absolute."""
    n = min(len(run["z"]), len(ref["z"]))
    body = (ref["phi"][:n] > 0.3) & np.isfinite(run["vx"][:n]) & np.isfinite(ref["vx"][:n])
    dv = run["vx"][:n][body] - ref["vx"][:n][body]
    dphi = run["phi"][:n][body] - ref["phi"][:n][body]
    return (np.sqrt(np.mean(dv ** 2)) / np.sqrt(np.mean(ref["vx"][:n][body] ** 2)),
            np.sqrt(np.mean(dphi ** 2)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("out_txt")
    ap.add_argument("out_png")
    ap.add_argument("--time", type=float, default=0.5, help="tau of flow per run (profiles over the second half)")
    ap.add_argument("--dts", default="2.5e-5,5e-5,1e-4,2e-4,4e-4,8e-4")
    ap.add_argument("--work")
    ap.add_argument("--header", default="")
    a = ap.parse_args()
    work = a.work or tempfile.mkdtemp()
    build = os.path.abspath(a.build)
    try:
        dts = [float(x) for x in a.dts.split(",")]
    except ValueError:
        print(f"work_precision.py: DTS {a.dts!r}: wanted time steps separated by commas, e.g. 5e-5,1e-4,2e-4",
              file=sys.stderr)
        sys.exit(2)
    if not dts or any(not (dt > 0.0) for dt in dts) or not (a.time > 0.0):
        print(f"work_precision.py: DTS {a.dts!r}, TIME_TAU {a.time}: wanted positive numbers", file=sys.stderr)
        sys.exit(2)
    dense = os.path.join(ROOT, "tests/data/restart/dense_pile.lmp")
    # The limit `plugflow check` prints for this scene, appended to the list.
    probe = os.path.join(work, "probe")
    os.makedirs(probe, exist_ok=True)
    shutil.copy(dense, os.path.join(probe, "state.lmp"))
    shutil.copy(os.path.join(ROOT, "bench/scenes/wp_chute.toml"), os.path.join(probe, "scene.toml"))
    check = sh([f"{build}/plugflow", "check", os.path.join(probe, "scene.toml")]).stdout
    limit = float(re.search(r"stability limit ([0-9.eE+-]+)", check).group(1))
    dts.append(float("%.3g" % (limit * 0.999)))
    head = sh([f"{build}/bench/head_on"] + [repr(x) for x in dts]).stdout.splitlines()
    head_rows = {float(l.split()[0]): [float(x) for x in l.split()[1:]] for l in head if not l.startswith(("#", " " * 8 + "dt"))}

    perturbed = os.path.join(work, "perturbed.lmp")
    sh(["/usr/bin/python3", os.path.join(ROOT, "bench/tile_lammps.py"), dense, perturbed, "--perturb", "1e-9"])
    runs = [chute_run(build, work, f"dt_{dt:g}", dense, dt, a.time) for dt in dts]
    ref = runs[0]
    noise = chute_run(build, work, "ref_perturbed", perturbed, dts[0], a.time)
    noise_v, noise_phi = profile_error(noise, ref)
    # A 1e-9 kick has not saturated in a short run; the difference a change of
    # dt makes is larger from the first step. Second floor: dt = 1e-4 against
    # itself with one grain's vx changed by 1e-6.
    kicked = os.path.join(work, "kicked.lmp")
    sh(["/usr/bin/python3", os.path.join(ROOT, "bench/tile_lammps.py"), dense, kicked, "--perturb", "1e-6"])
    base_1e4 = next((r for r in runs if r["dt"] == 1e-4 and "failed" not in r), None)
    noise2 = chute_run(build, work, "kicked_1e-4", kicked, 1e-4, a.time) if base_1e4 else None
    noise2_v, noise2_phi = profile_error(noise2, base_1e4) if noise2 else (np.nan, np.nan)

    lines = [a.header.rstrip("\n")] if a.header else []
    lines.append(f"# chute: dense_pile.lmp (3300 mobile grains, 10 x 10), theta 24, A = 0, gamma_t = 0, {a.time} tau "
                 f"of flow per run, profiles over {a.time / 2}..{a.time} tau, 2 threads; stability limit "
                 f"(plugflow check) {limit:.4g}")
    lines.append(f"# head-on: {head[0].lstrip('# ')}")
    lines.append(f"{'dt':>9} {'t_c/dt':>7} {'s/tau':>8} {'cpu s/tau':>9} {'e_n err':>9} {'e_n max':>9} "
                 f"{'t_c err':>9} {'budget R':>9} {'engine res':>10} {'vx err':>8} {'phi err':>8}")
    table = []
    for r in runs:
        h = head_rows.get(float(repr(r["dt"])), [np.nan] * 7)
        if "failed" in r:
            lines.append(f"{r['dt']:9.3g} failed: {r['failed']}")
            continue
        ev, ep = profile_error(r, ref) if r is not ref else (0.0, 0.0)
        table.append((r["dt"], r["wall_per_tau"], r["cpu_per_tau"], h[2], h[3], h[6], r["budget_rel"], ev, ep))
        lines.append(f"{r['dt']:9.3g} {h[0]:7.1f} {r['wall_per_tau']:8.1f} {r['cpu_per_tau']:9.1f} {h[2]:9.2e} "
                     f"{h[3]:9.2e} {h[5]:9.2e} {r['budget_rel']:9.2e} {r['engine_residual']:10.2e} {ev:8.2e} {ep:8.2e}")
    lines.append(f"{'noise':>9} {'':7} {noise['wall_per_tau']:8.1f} {noise['cpu_per_tau']:9.1f} {'':9} {'':9} {'':9} "
                 f"{noise['budget_rel']:9.2e} {noise['engine_residual']:10.2e} {noise_v:8.2e} {noise_phi:8.2e}")
    if noise2:
        lines.append(f"{'noise 2':>9} {'':7} {noise2['wall_per_tau']:8.1f} {noise2['cpu_per_tau']:9.1f} {'':9} {'':9} "
                     f"{'':9} {noise2['budget_rel']:9.2e} {noise2['engine_residual']:10.2e} {noise2_v:8.2e} {noise2_phi:8.2e}")
    lines += [
        "# s/tau: wall seconds of the step loop per tau (the run's done: line); cpu s/tau: user+sys of the whole run",
        "# e_n err, t_c err: relative error of the mean over 16 contact phases; e_n max: worst single collision",
        "# budget R: (W_gravity - D_normal - D_friction - dKE - dU_springs) / W_gravity over the run",
        "# engine res: the engine's budget_residual (discrete identity, m g d) at the end",
        "# vx err: RMS of v_x - v_x(ref) over the body (phi_ref > 0.3) / RMS v_x(ref); phi err: RMS of phi - phi_ref",
        "# noise: the 2.5e-5 reference with one grain's vx changed by 1e-9 (chaotic divergence: the floor for vx/phi)",
        "# noise 2: the dt = 1e-4 run with one grain's vx changed by 1e-6, against the dt = 1e-4 run (a kick nearer",
        "#   the size of what a change of dt does: the spread of a short window's profiles once chaos has set in)",
    ]
    text = "\n".join(lines)
    print(text)
    open(a.out_txt, "w").write(text + "\n")
    json.dump({"table": table, "noise": [noise_v, noise_phi], "noise2": [noise2_v, noise2_phi], "limit": limit},
              open(os.path.splitext(a.out_txt)[0] + ".json", "w"), indent=1)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array(table, float)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for col, lab, mk in ((3, "|e_n err| (mean of phases)", "o"), (4, "e_n err, worst collision", "v"),
                         (5, "|t_c err|", "s"), (6, "|energy budget R| / W_g", "^"),
                         (7, "v_x profile err", "D"), (8, "phi profile err", "x")):
        y = np.abs(t[:, col])
        keep = y > 0
        ax[0].loglog(t[keep, 0], y[keep], mk + "-", label=lab)
    ax[0].axhline(noise_v, color="C4", ls=":", label="v_x noise floor (chaos)")
    ax[0].axhline(noise_phi, color="C5", ls=":", label="phi noise floor")
    if np.isfinite(noise2_v):
        ax[0].axhline(noise2_v, color="C4", ls="--", lw=0.8, label="v_x spread, 1e-6 kick at dt 1e-4")
        ax[0].axhline(noise2_phi, color="C5", ls="--", lw=0.8, label="phi spread, 1e-6 kick at dt 1e-4")
    ax[0].axvline(limit, color="k", ls="--", lw=0.8)
    ax[0].axvline(1e-4, color="grey", ls="-.", lw=0.8)
    ax[0].set_xlabel("dt (tau)  [dashed: stability limit; dash-dot: paper's 1e-4]")
    ax[0].set_ylabel("relative error")
    ax[0].legend(fontsize=7)
    for col, lab, mk in ((3, "e_n", "o"), (5, "t_c", "s"), (6, "energy budget", "^"), (7, "v_x profile", "D")):
        y = np.abs(t[:, col])
        keep = y > 0
        ax[1].loglog(t[keep, 1], y[keep], mk + "-", label=lab)
    ax[1].set_xlabel("wall s per tau (3300 grains, 2 threads; see the load in the .txt)")
    ax[1].set_ylabel("relative error")
    ax[1].set_title("work-precision")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(a.out_png, dpi=110)


if __name__ == "__main__":
    main()
