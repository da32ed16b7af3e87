// A synthetic run folder for timing the analysis at scale (issue 4, point 8),
// written with the project's own writers so the analyzer reads it exactly as
// a real run:
//
//   build/bench/make_synthetic_dump OUT_DIR [--grains N] [--frames F] [--seed S]
//                                   [--flow-time T]
//
//   OUT_DIR/scene.toml  the paper's H = 300 d scene (runs/paper/H300.toml:
//                       40 x 10 box, 22 degrees, A = 0.8, ell = 0.01) with
//                       pile.count = the mobile grains below
//   OUT_DIR/dump.h5     io/h5md_writer: one frame of the settled pile at
//                       step 0, then F frames evenly over T tau of flow
//                       (default 100 tau: 5 steady windows of 20 tau);
//                       observables every 0.1 tau, angle_deg 0 for the 5 tau
//                       of settling, then 22
//   OUT_DIR/run_state   "finished"
//
// N grains (default 125000) on a lattice over the box area, volume fraction
// 0.59 in the flowing layer and 0.56 in the plug (a tanh step 2 d wide), the
// mobile grains of a layer spread evenly over its height in random order (no
// layering in the slabs); the bottom layer is frozen (the base).
// Flow: the paper's picture, a Bagnold profile v_x = V [1 - (1 - z/h)^(3/2)]
// below h = H - w (w of paper eq. 10) and a plug moving at V above, plus
// thermal noise; the grains are advected with it between frames. Virials
// carry the weight of the column above each grain, L(z) = int_z^H phi / phi(z)
// (W_zz = cos(theta) L, W_xz = W_zx = -sin(theta) L, W_xx = W_yy = 0.9 W_zz,
// each with 30 % noise), so the stresses have the magnitude of a real run and
// meet the momentum balance. Kinetic energy is flat with 1 % noise, so
// `plugflow-analyze steady` says steady.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "engine/simulation.hpp"
#include "io/h5md_writer.hpp"
#include "io/scene_toml.hpp"

using namespace plugflow;

namespace {

struct Options {
  std::string out;
  std::size_t grains = 125000, frames = 100;
  std::uint64_t seed = 1;
  double flow_time = 100.0;  // tau
};

// The keys of runs/paper/H300.toml; pile.count, the output cadence and the
// flow steps are filled in for the synthetic run.
std::string scene_text(std::int64_t mobile, std::int64_t flow_steps, std::int64_t dump_every) {
  return "[box]\nlx = 40.0\nly = 10.0\n"
         "[base]\nthickness = 1.0\nseed = 1\n"
         "[pile]\ncount = " + std::to_string(mobile) + "\nseed = 2\nsettle_time = 5.0\n"
         "[gravity]\nangle_deg = 22.0\n"
         "[contact]\nkn = 2e5\ngamma_n = 50.0\ngamma_t = 0.0\nmu = 0.5\n"
         "[cohesion]\nA = 0.8\nell = 0.01\n"
         "[run]\ndt = 1e-4\nsteps = " + std::to_string(flow_steps) + "\n"
         "[output]\ndump_every = " + std::to_string(dump_every) + "\nthermo_every = 1000\ncheckpoint_every = 500000\n";
}

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr,
               "make_synthetic_dump: %s\nusage: make_synthetic_dump OUT_DIR [--grains N] [--frames F] [--seed S] "
               "[--flow-time T]\n",
               why);
  std::exit(2);
}

Options parse(int argc, char** argv) {
  Options o;
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    auto value = [&]() -> std::string {
      if (k + 1 >= argc) usage((a + " needs a value").c_str());
      return argv[++k];
    };
    if (a == "--grains") o.grains = std::stoul(value());
    else if (a == "--frames") o.frames = std::stoul(value());
    else if (a == "--seed") o.seed = std::stoull(value());
    else if (a == "--flow-time") o.flow_time = std::stod(value());
    else if (!a.empty() && a[0] == '-') usage(("unknown option " + a).c_str());
    else if (o.out.empty()) o.out = a;
    else usage("one OUT_DIR only");
  }
  if (o.out.empty()) usage("OUT_DIR missing");
  if (o.grains < 100) usage("--grains must be at least 100");
  if (o.frames < 1) usage("--frames must be at least 1");
  if (!(o.flow_time > 0)) usage("--flow-time must be positive");
  return o;
}

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  const double t_start = now();
  const double dt = 1e-4, theta_deg = 22.0, theta = theta_deg * std::numbers::pi / 180.0;
  const std::int64_t thermo_every = 1000;
  const std::int64_t settle_steps = 50000;  // 5 tau at angle 0
  const auto flow_steps = static_cast<std::int64_t>(std::llround(o.flow_time / dt / thermo_every)) * thermo_every;
  const std::int64_t dump_every = std::max<std::int64_t>(1, flow_steps / static_cast<std::int64_t>(o.frames));

  // Lattice across the periodic box (integer cells), layers spaced for a
  // volume fraction of 0.59 in the flowing layer and 0.56 in the plug (the
  // volume-fraction step that `plug` fits); the plug of paper eq. 10,
  // w = A (1 - 1/e) / (ell sin theta), or half the slab if that is thicker.
  const double lx = 40.0, ly = 10.0, phi_flow = 0.59, phi_plug = 0.56, grain_volume = std::numbers::pi / 6.0;
  const double a0 = std::cbrt(grain_volume / phi_flow);
  const auto nx = static_cast<std::size_t>(std::max(1.0, std::round(lx / a0)));
  const auto ny = static_cast<std::size_t>(std::max(1.0, std::round(ly / a0)));
  const double ax = lx / static_cast<double>(nx), ay = ly / static_cast<double>(ny);
  const std::size_t per_layer = nx * ny, layers = (o.grains + per_layer - 1) / per_layer;
  const double layer_volume = grain_volume * static_cast<double>(per_layer) / (lx * ly);  // d
  const double top_estimate = static_cast<double>(layers) * layer_volume / (0.5 * (phi_flow + phi_plug));
  const double w_predicted = 0.8 * (1.0 - std::exp(-1.0)) / (0.01 * std::sin(theta));
  const double h = top_estimate - std::min(w_predicted, 0.5 * top_estimate);  // top of the flowing layer
  // The step between the two, 2 d wide (the plug edge of a run is not sharp).
  auto phi_at = [&](double z) { return phi_flow + (phi_plug - phi_flow) * 0.5 * (1.0 + std::tanh((z - h) / 2.0)); };
  std::vector<double> layer_z(layers), layer_dz(layers);
  for (std::size_t l = 0; l < layers; ++l) {
    if (l > 0) layer_z[l] = layer_z[l - 1] + 0.5 * layer_dz[l - 1];
    else layer_z[l] = 0.5;
    layer_dz[l] = layer_volume / phi_at(layer_z[l]);
    if (l > 0) layer_z[l] += 0.5 * layer_dz[l];
  }
  const double top = layer_z.back() + 0.5;  // surface height H
  const double w_plug = top - h, v_plug = 30.0, thermal = 0.1, jitter = 0.04;
  auto flow_vx = [&](double z) {
    if (z <= 0.5) return 0.0;
    const double s = std::min(1.0, (z - 0.5) / (h - 0.5));
    return v_plug * (1.0 - std::pow(1.0 - s, 1.5));
  };

  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);

  // Grains: lattice sites in layer order (as the engine's spatial sort keeps
  // them roughly); ids a fixed random permutation, as imported files have.
  GrainStore g;
  std::vector<std::int64_t> ids(o.grains);
  for (std::size_t i = 0; i < o.grains; ++i) ids[i] = static_cast<std::int64_t>(i + 1);
  std::shuffle(ids.begin(), ids.end(), rng);
  std::vector<double> x0(o.grains), y0(o.grains), z0(o.grains), load(o.grains);
  std::size_t frozen = 0;
  // Mobile grains spread evenly over the height of their layer, in random
  // order.
  std::vector<std::size_t> rank(per_layer);
  for (std::size_t i = 0; i < o.grains; ++i) {
    const std::size_t layer = i / per_layer, in = i % per_layer;
    const bool is_frozen = layer == 0;
    if (in == 0) {
      for (std::size_t k = 0; k < per_layer; ++k) rank[k] = k;
      std::shuffle(rank.begin(), rank.end(), rng);
    }
    const double offset = is_frozen ? 0.0 : (static_cast<double>(rank[in]) + 0.5) / static_cast<double>(per_layer) - 0.5;
    x0[i] = (static_cast<double>(in % nx) + 0.5) * ax;
    y0[i] = (static_cast<double>(in / nx) + 0.5) * ay;
    z0[i] = layer_z[layer] + offset * layer_dz[layer];
    // Weight of the grains above, m g, per grain at this height: the stress
    // rho_p g int_z^H phi over the number density, in layers of the pile.
    const std::size_t above_layers = layers - 1 - layer;
    const double top_fill = static_cast<double>(o.grains - (layers - 1) * per_layer) / static_cast<double>(per_layer);
    load[i] = ((above_layers > 0 ? static_cast<double>(above_layers) - 1.0 + top_fill : 0.0) + 0.5 - offset) *
              layer_dz[layer];
    frozen += is_frozen ? 1 : 0;
    g.add(ids[i], x0[i], y0[i], z0[i], 0.5, 1.0, is_frozen, is_frozen ? 2 : 1);
  }
  const std::size_t mobile = o.grains - frozen;

  namespace fs = std::filesystem;
  fs::create_directories(o.out);
  {
    const Scene scene = parse_scene(scene_text(static_cast<std::int64_t>(mobile), flow_steps, dump_every),
                                    "make_synthetic_dump", o.out)
                            .scene;
    std::ofstream(fs::path(o.out) / "scene.toml") << scene_to_toml(scene);
  }

  H5mdWriter dump((fs::path(o.out) / "dump.h5").string(), Box{lx, ly}, o.grains);
  std::vector<double> virial(9 * o.grains);

  // One frame at time t (tau since the tilt; < 0: the settled pile at rest).
  auto make_frame = [&](double t_flow) {
    const bool flowing = t_flow >= 0.0;
    const double c = flowing ? std::cos(theta) : 1.0, s = flowing ? std::sin(theta) : 0.0;
    for (std::size_t i = 0; i < o.grains; ++i) {
      const bool fz = g.frozen[i] != 0;
      const double jx = fz ? 0.0 : jitter * uniform(rng), jy = fz ? 0.0 : jitter * uniform(rng),
                   jz = fz ? 0.0 : jitter * uniform(rng);
      const double vbar = fz || !flowing ? 0.0 : flow_vx(z0[i]);
      const double xu = x0[i] + vbar * std::max(0.0, t_flow) + jx;
      const double img = std::floor(xu / lx);
      g.x[i] = xu - img * lx;
      g.image_x[i] = static_cast<std::int32_t>(img);
      g.y[i] = y0[i] + jy - ly * std::floor((y0[i] + jy) / ly);
      g.z[i] = z0[i] + jz;
      const double noise = fz ? 0.0 : (flowing ? thermal : 1e-3);
      g.vx[i] = vbar + noise * normal(rng);
      g.vy[i] = noise * normal(rng);
      g.vz[i] = noise * normal(rng);
      g.wx[i] = noise * normal(rng);
      g.wy[i] = noise * normal(rng);
      g.wz[i] = noise * normal(rng);
      double* w = &virial[9 * i];
      const double wzz = c * load[i] * (1.0 + 0.3 * normal(rng));
      const double wxz = -s * load[i] * (1.0 + 0.3 * normal(rng));
      w[0] = 0.9 * c * load[i] * (1.0 + 0.3 * normal(rng));
      w[4] = 0.9 * c * load[i] * (1.0 + 0.3 * normal(rng));
      w[8] = wzz;
      w[2] = w[6] = wxz;
      w[1] = w[3] = 0.05 * c * load[i] * normal(rng);
      w[5] = w[7] = 0.05 * c * load[i] * normal(rng);
    }
  };

  // Kinetic energy of the flow (mobile grains), for flat observables.
  double ke_flow = 0.0, pe = 0.0;
  for (std::size_t i = 0; i < o.grains; ++i)
    if (!g.frozen[i]) {
      const double v = flow_vx(z0[i]);
      ke_flow += 0.5 * (v * v + 3.0 * thermal * thermal);
      pe += z0[i];
    }

  Observables obs;
  auto observe = [&](std::int64_t step) {
    const double t = static_cast<double>(step) * dt, t_flow = t - static_cast<double>(settle_steps) * dt;
    const bool flowing = step > settle_steps;
    obs.step = step;
    obs.time = t;
    obs.angle_deg = flowing ? theta_deg : 0.0;
    const double ke = flowing ? ke_flow : 1e-3 * static_cast<double>(mobile) * std::exp(-t);
    obs.kinetic_translational = ke * (1.0 + 0.01 * normal(rng));
    obs.kinetic_rotational = 0.05 * ke * (1.0 + 0.01 * normal(rng));
    obs.potential_gravity = pe * (flowing ? std::cos(theta) : 1.0);
    obs.energy_normal_spring = 1e-3 * static_cast<double>(o.grains) * (1.0 + 0.01 * normal(rng));
    obs.energy_tangential_spring = 0.3 * obs.energy_normal_spring;
    obs.energy_cohesion = -0.8 * 3.0 * static_cast<double>(o.grains) * (1.0 + 0.01 * normal(rng));
    obs.contacts = static_cast<std::int64_t>(3 * o.grains);
    obs.neighbour_builds = step / 50;
    obs.max_overlap = 0.01 * (1.0 + 0.1 * std::abs(normal(rng)));
    const double power = flowing ? ke_flow * 1e-2 : 0.0;  // gravity work rate, all dissipated
    obs.work_gravity = power * std::max(0.0, t_flow);
    obs.work_normal_spring = obs.work_tangential = obs.work_cohesion = 0.0;
    obs.dissipation_normal = 0.6 * obs.work_gravity;
    obs.dissipation_friction = 0.4 * obs.work_gravity;
    obs.budget_residual = 1e-6 * ke_flow * normal(rng);
    dump.write_observables(obs);
  };

  // In step order, as the run loop: observables, then the frame of that step.
  const std::int64_t last = settle_steps + flow_steps;
  std::size_t frames_written = 0;
  auto frames_up_to = [&](std::int64_t step) {
    while (frames_written < o.frames) {
      const std::int64_t fstep = settle_steps + static_cast<std::int64_t>(frames_written + 1) * dump_every;
      if (fstep > step) break;
      make_frame(static_cast<double>(fstep - settle_steps) * dt);
      dump.write_frame(fstep, static_cast<double>(fstep) * dt, g, virial);
      ++frames_written;
    }
  };
  for (std::int64_t step = 0; step <= last; step += thermo_every) {
    frames_up_to(step - 1);  // frames between thermo rows (dump_every not a multiple of them)
    observe(step);
    if (step == 0) {
      make_frame(-1.0);
      dump.write_frame(0, 0.0, g, virial);
    }
    frames_up_to(step);
  }
  dump.close();
  std::ofstream(fs::path(o.out) / "run_state") << "finished\n";
  std::printf("%s: %zu grains (%zu frozen, %zu mobile; %zu layers of %zu, surface at %.1f d, plug %.1f d), "
              "1 + %zu frames, tilt at t = %.1f tau, flow %.1f tau, %.1f s\n",
              o.out.c_str(), o.grains, frozen, mobile, layers, per_layer, top, w_plug, frames_written,
              static_cast<double>(settle_steps) * dt, static_cast<double>(flow_steps) * dt, now() - t_start);
  return 0;
}
