// Height profiles of a run (see profiles.hpp for every convention).
#include "analysis/profiles.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "analysis/block_average.hpp"
#include "io/input_error.hpp"

namespace plugflow::analysis {

const char* const kGdotMethod =
    "least-squares slope of vx(z) over 5 slabs (k-2..k+2; fewer at the ends and next to empty slabs, at least 2)";

namespace {

constexpr double kRadius = 0.5;  // the dump has no radius: SPEC 1 grains
constexpr double kMass = 1.0;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kRhoP = 6.0 / std::numbers::pi;

// Sums over the frames of one block, per slab.
struct SlabSums {
  std::size_t frames = 0;
  std::vector<double> vol_all, vol_mobile, mass, count, contacts;
  std::vector<std::array<double, 3>> p;    // sum m v
  std::vector<std::array<double, 6>> kk;   // sum m v_a v_b: xx yy zz xy xz yz
  std::vector<std::array<double, 6>> vir;  // sum of symmetrised virial, same order

  std::size_t size() const { return vol_all.size(); }
  void grow(std::size_t n) {
    if (n <= size()) return;
    vol_all.resize(n, 0.0);
    vol_mobile.resize(n, 0.0);
    mass.resize(n, 0.0);
    count.resize(n, 0.0);
    contacts.resize(n, 0.0);
    p.resize(n, {0, 0, 0});
    kk.resize(n, {0, 0, 0, 0, 0, 0});
    vir.resize(n, {0, 0, 0, 0, 0, 0});
  }
};

// Per-frame scratch, reused from frame to frame.
struct Workspace {
  std::vector<std::size_t> cell_of, cell_start, cell_items, fill;
  std::vector<double> packed;  // positions in cell order, 3 per grain
  std::vector<std::uint32_t> contacts;
};

double wrap(double x, double length) {
  double r = x - length * std::floor(x / length);
  if (r >= length) r -= length;
  if (r < 0.0) r = 0.0;
  return r;
}

// The distinct cells c - 1, c, c + 1 of a periodic row of nc cells, as at
// most two runs of consecutive cells [first, last] (cells of a row are
// consecutive in the cell list, so a run is one range of grains).
struct Around {
  std::size_t first[2], last[2];
  int runs = 0;
};
std::vector<Around> around(std::size_t nc) {
  std::vector<Around> out(nc);
  for (std::size_t c = 0; c < nc; ++c) {
    Around& a = out[c];
    if (nc <= 3) {
      a.first[0] = 0, a.last[0] = nc - 1, a.runs = 1;
    } else if (c == 0) {
      a.first[0] = 0, a.last[0] = 1, a.first[1] = a.last[1] = nc - 1, a.runs = 2;
    } else if (c == nc - 1) {
      a.first[0] = 0, a.last[0] = 0, a.first[1] = nc - 2, a.last[1] = nc - 1, a.runs = 2;
    } else {
      a.first[0] = c - 1, a.last[0] = c + 1, a.runs = 1;
    }
  }
  return out;
}

// Minimum image of a difference along a periodic edge: the same value as
// d - length * nearbyint(d / length) (a pair near half an edge apart is far
// from touching, so ties cannot change a count), without the libm call.
inline double minimum_image(double d, double length, double half) {
  if (d > half) {
    d -= length;
    if (d > half) d -= length * std::nearbyint(d / length);  // unwrapped input
  } else if (d < -half) {
    d += length;
    if (d < -half) d -= length * std::nearbyint(d / length);
  }
  return d;
}

// Number of overlapping neighbours (centre distance < 2 R, any neighbour)
// of every grain, with a cell list; minimum image in x and y. Positions are
// copied in cell order so that a cell's neighbours are close in memory;
// grains are counted in parallel, each writing only its own count (integers:
// the same for any thread count).
void count_contacts(const Frame& fr, double lx, double ly, Workspace& ws) {
  const std::size_t n = fr.id.size();
  const double reach = 2.0 * kRadius;
  const std::size_t ncx = std::max<std::size_t>(1, static_cast<std::size_t>(std::floor(lx / reach)));
  const std::size_t ncy = std::max<std::size_t>(1, static_cast<std::size_t>(std::floor(ly / reach)));
  const double wx = lx / static_cast<double>(ncx), wy = ly / static_cast<double>(ncy);
  double zmin = std::numeric_limits<double>::infinity(), zmax = -zmin;
  for (std::size_t i = 0; i < n; ++i) {
    zmin = std::min(zmin, fr.position[3 * i + 2]);
    zmax = std::max(zmax, fr.position[3 * i + 2]);
  }
  // Cells at least `reach` high; no more z layers than ~4 grains per column
  // cell on average needs (a stray grain far up must not blow the grid up).
  const double span = zmax - zmin;
  const std::size_t max_layers = std::max<std::size_t>(1, 4 * n / (ncx * ncy) + 1);
  std::size_t ncz = std::min<std::size_t>(max_layers, static_cast<std::size_t>(std::floor(span / reach)) + 1);
  ncz = std::max<std::size_t>(ncz, 1);
  const double wz = std::max(reach, span / static_cast<double>(ncz) * (1.0 + 1e-12));
  const std::size_t cells = ncx * ncy * ncz;
  ws.cell_of.resize(n);
  ws.cell_start.assign(cells + 1, 0);
  ws.cell_items.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t cx = std::min(ncx - 1, static_cast<std::size_t>(wrap(fr.position[3 * i], lx) / wx));
    const std::size_t cy = std::min(ncy - 1, static_cast<std::size_t>(wrap(fr.position[3 * i + 1], ly) / wy));
    const std::size_t cz =
        std::min(ncz - 1, static_cast<std::size_t>(std::max(0.0, (fr.position[3 * i + 2] - zmin) / wz)));
    ws.cell_of[i] = (cz * ncy + cy) * ncx + cx;
    ++ws.cell_start[ws.cell_of[i] + 1];
  }
  for (std::size_t c = 0; c < cells; ++c) ws.cell_start[c + 1] += ws.cell_start[c];
  ws.fill.assign(ws.cell_start.begin(), ws.cell_start.end() - 1);
  ws.packed.resize(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t slot = ws.fill[ws.cell_of[i]]++;
    ws.cell_items[slot] = i;
    for (int a = 0; a < 3; ++a) ws.packed[3 * slot + a] = fr.position[3 * i + a];
  }
  ws.contacts.assign(n, 0);
  const double reach2 = reach * reach, half_lx = 0.5 * lx, half_ly = 0.5 * ly;
  const std::vector<Around> xs = around(ncx), ys = around(ncy);
  const double* pos = ws.packed.data();
  const std::size_t* start = ws.cell_start.data();
  const auto slots = static_cast<std::ptrdiff_t>(n);
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t si = 0; si < slots; ++si) {
    const auto self = static_cast<std::size_t>(si);
    const std::size_t i = ws.cell_items[self];
    if (fr.frozen[i]) continue;  // counted for mobile grains only
    const std::size_t c = ws.cell_of[i];
    const std::size_t cx = c % ncx, cy = (c / ncx) % ncy, cz = c / (ncx * ncy);
    const double xi = pos[3 * self], yi = pos[3 * self + 1], zi = pos[3 * self + 2];
    std::uint32_t k = 0;
    for (std::size_t z = (cz == 0 ? 0 : cz - 1); z <= std::min(ncz - 1, cz + 1); ++z)
      for (int b = 0; b < ys[cy].runs; ++b)
        for (std::size_t y = ys[cy].first[b]; y <= ys[cy].last[b]; ++y)
          for (int a = 0; a < xs[cx].runs; ++a) {
            const std::size_t row = (z * ncy + y) * ncx;
            for (std::size_t s = start[row + xs[cx].first[a]]; s < start[row + xs[cx].last[a] + 1]; ++s) {
              if (s == self) continue;
              const double dz = zi - pos[3 * s + 2];
              const double dx = minimum_image(xi - pos[3 * s], lx, half_lx);
              const double dy = minimum_image(yi - pos[3 * s + 1], ly, half_ly);
              if (dx * dx + dy * dy + dz * dz < reach2) ++k;
            }
          }
    ws.contacts[i] = k;
  }
}

// Adds one frame to the block sums.
void accumulate(const Frame& fr, double lx, double ly, double bin, SlabSums& s, Workspace& ws) {
  const std::size_t n = fr.id.size();
  double ztop = -std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < n; ++i) ztop = std::max(ztop, fr.position[3 * i + 2] + kRadius);
  const std::size_t slabs = ztop > 0.0 ? std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(ztop / bin))) : 1;
  s.grow(slabs);
  count_contacts(fr, lx, ly, ws);
  for (std::size_t i = 0; i < n; ++i) {
    const double zc = fr.position[3 * i + 2];
    const bool mobile = fr.frozen[i] == 0;
    const double lo = zc - kRadius, hi = zc + kRadius;
    if (hi > 0.0) {
      const std::size_t k0 = lo <= 0.0 ? 0 : static_cast<std::size_t>(std::floor(lo / bin));
      const std::size_t k1 = std::min(slabs - 1, static_cast<std::size_t>(std::floor(hi / bin)));
      for (std::size_t k = k0; k <= k1; ++k) {
        const double v = sphere_slab_volume(zc, kRadius, static_cast<double>(k) * bin, static_cast<double>(k + 1) * bin);
        s.vol_all[k] += v;
        if (mobile) s.vol_mobile[k] += v;
      }
    }
    if (!mobile || zc < 0.0) continue;
    const std::size_t k = std::min(slabs - 1, static_cast<std::size_t>(std::floor(zc / bin)));
    const double vx = fr.velocity[3 * i], vy = fr.velocity[3 * i + 1], vz = fr.velocity[3 * i + 2];
    s.mass[k] += kMass;
    s.count[k] += 1.0;
    s.contacts[k] += ws.contacts[i];
    s.p[k][0] += kMass * vx;
    s.p[k][1] += kMass * vy;
    s.p[k][2] += kMass * vz;
    auto& q = s.kk[k];
    q[0] += kMass * vx * vx;
    q[1] += kMass * vy * vy;
    q[2] += kMass * vz * vz;
    q[3] += kMass * vx * vy;
    q[4] += kMass * vx * vz;
    q[5] += kMass * vy * vz;
    const double* w = &fr.virial[9 * i];
    auto& r = s.vir[k];
    r[0] += w[0];
    r[1] += w[4];
    r[2] += w[8];
    r[3] += 0.5 * (w[1] + w[3]);
    r[4] += 0.5 * (w[2] + w[6]);
    r[5] += 0.5 * (w[5] + w[7]);
  }
  ++s.frames;
}

// Value columns, in CSV order (each gets an _err twin).
const std::vector<std::string> kValueColumns = {
    "phi", "vx",  "vy",  "vz",  "gdot", "T",       "coordination", "sxx",     "syy",        "szz",        "sxy",
    "sxz", "syz", "sxz_kin", "sxz_con", "szz_kin", "szz_con",      "balance_xz", "balance_zz", "grains"};

std::vector<double> slope_fit(const std::vector<double>& z, const std::vector<double>& v) {
  const std::size_t n = v.size();
  std::vector<double> out(n, kNaN);
  for (std::size_t k = 0; k < n; ++k) {
    if (!std::isfinite(v[k])) continue;
    double sz = 0, sv = 0, m = 0;
    const std::size_t lo = k >= 2 ? k - 2 : 0, hi = std::min(n - 1, k + 2);
    for (std::size_t j = lo; j <= hi; ++j)
      if (std::isfinite(v[j])) {
        sz += z[j];
        sv += v[j];
        m += 1;
      }
    if (m < 2) continue;
    const double zm = sz / m, vm = sv / m;
    double num = 0, den = 0;
    for (std::size_t j = lo; j <= hi; ++j)
      if (std::isfinite(v[j])) {
        num += (z[j] - zm) * (v[j] - vm);
        den += (z[j] - zm) * (z[j] - zm);
      }
    if (den > 0) out[k] = num / den;
  }
  return out;
}

// Every value column from one set of sums.
std::vector<std::vector<double>> estimate(const SlabSums& s, double lx, double ly, double bin, double angle_deg,
                                          double g) {
  const std::size_t n = s.size();
  const double nf = static_cast<double>(s.frames);
  const double vol = lx * ly * bin * nf;  // slab volume times frames
  std::vector<std::vector<double>> c(kValueColumns.size(), std::vector<double>(n, kNaN));
  enum { PHI, VX, VY, VZ, GDOT, T, COORD, SXX, SYY, SZZ, SXY, SXZ, SYZ, SXZK, SXZC, SZZK, SZZC, BXZ, BZZ, GR };
  std::vector<double> z(n), phi_mobile(n);
  for (std::size_t k = 0; k < n; ++k) {
    z[k] = (static_cast<double>(k) + 0.5) * bin;
    c[PHI][k] = s.vol_all[k] / vol;
    phi_mobile[k] = s.vol_mobile[k] / vol;
    c[GR][k] = s.count[k] / nf;
    const double m = s.mass[k];
    std::array<double, 6> kin{0, 0, 0, 0, 0, 0};
    if (m > 0) {
      const double v[3] = {s.p[k][0] / m, s.p[k][1] / m, s.p[k][2] / m};
      c[VX][k] = v[0];
      c[VY][k] = v[1];
      c[VZ][k] = v[2];
      const int a[6] = {0, 1, 2, 0, 0, 1}, b[6] = {0, 1, 2, 1, 2, 2};
      // sum m (v - vbar)(v - vbar) = sum m v v - M vbar vbar
      for (int q = 0; q < 6; ++q) kin[q] = s.kk[k][q] - m * v[a[q]] * v[b[q]];
      c[T][k] = (kin[0] + kin[1] + kin[2]) / (3.0 * m);
      c[COORD][k] = s.contacts[k] / s.count[k];
    }
    // Normal components as the pressure tensor P (compression positive);
    // shear components as -P_ab, positive for the shear stress that
    // resists downhill flow (see profiles.hpp).
    const int col[6] = {SXX, SYY, SZZ, SXY, SXZ, SYZ};
    const double sign[6] = {1, 1, 1, -1, -1, -1};
    for (int q = 0; q < 6; ++q) c[col[q]][k] = sign[q] * (kin[q] + s.vir[k][q]) / vol;
    c[SXZK][k] = -kin[4] / vol;
    c[SXZC][k] = -s.vir[k][4] / vol;
    c[SZZK][k] = kin[2] / vol;
    c[SZZC][k] = s.vir[k][2] / vol;
  }
  c[GDOT] = slope_fit(z, c[VX]);
  // Weight per area of the mobile grains above the slab centre.
  const double theta = angle_deg * std::numbers::pi / 180.0;
  double above = 0.0;
  for (std::size_t k = n; k-- > 0;) {
    const double w = kRhoP * g * bin * (above + 0.5 * phi_mobile[k]);
    above += phi_mobile[k];
    c[BXZ][k] = w * std::sin(theta);
    c[BZZ][k] = w * std::cos(theta);
  }
  return c;
}

bool within(double t, double lo, double hi) {
  const double eps_lo = 1e-9 * std::max(1.0, std::abs(lo)), eps_hi = 1e-9 * std::max(1.0, std::abs(hi));
  return t >= lo - eps_lo && t <= hi + eps_hi;
}

std::string fmt(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::ostringstream o;
  o << std::setprecision(12) << v;
  return o.str();
}

}  // namespace

const std::vector<double>& Profiles::column(const std::string& name) const {
  for (std::size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return columns[i];
  throw std::out_of_range("profiles: no column " + name);
}

double sphere_slab_volume(double zc, double r, double a, double b) {
  const double u1 = std::max(a - zc, -r), u2 = std::min(b - zc, r);
  if (u2 <= u1) return 0.0;
  auto f = [r](double u) { return std::numbers::pi * (r * r * u - u * u * u / 3.0); };
  return f(u2) - f(u1);
}

Profiles compute_profiles(const DumpReader& dump, const ProfileOptions& o) {
  const std::string& path = dump.path();
  if (!(o.bin > 0.0) || !std::isfinite(o.bin))
    throw InputError(path + ": --bin must be a positive slab thickness in d, got " + fmt(o.bin));
  if (o.blocks < 1) throw InputError(path + ": --blocks must be at least 1");
  Profiles p;
  p.bin = o.bin;
  p.lx = dump.lx();
  p.ly = dump.ly();
  p.angle_deg = o.angle_deg;
  p.g = o.g;
  const std::vector<double>& times = dump.times();
  const std::size_t nf = dump.frames();

  double from = -std::numeric_limits<double>::infinity();
  if (o.from) {
    from = *o.from;
    p.from_rule = "--from";
  } else {
    p.from_rule = "all frames (no tilt found in /observables/angle_deg)";
    if (dump.has_observable("angle_deg")) {
      const ObservableSeries a = dump.observable("angle_deg");
      for (std::size_t i = 0; i < a.values.size(); ++i)
        if (a.values[i] > 0.0) {
          from = a.times[i];
          p.from_rule = "from the tilt: first /observables/angle_deg > 0 at t = " + fmt(from);
          break;
        }
    }
  }
  const double to = o.to ? *o.to : std::numeric_limits<double>::infinity();
  std::vector<std::size_t> selected;
  for (std::size_t k = 0; k < nf; ++k)
    if (within(times[k], from, to)) selected.push_back(k);
  if (selected.empty()) {
    std::string have = nf == 0 ? std::string("no complete frames")
                               : std::to_string(nf) + " frames from t = " + fmt(times.front()) + " to " +
                                     fmt(times.back());
    throw InputError(path + ": no frames in the window [" + fmt(from) + ", " + fmt(to) + "] tau (" + p.from_rule +
                     "); the dump has " + have);
  }
  p.frames = selected.size();
  p.first_step = dump.steps()[selected.front()];
  p.last_step = dump.steps()[selected.back()];
  p.first_time = times[selected.front()];
  p.last_time = times[selected.back()];
  p.from = std::isfinite(from) ? from : p.first_time;
  p.to = std::isfinite(to) ? to : p.last_time;
  p.blocks = block_count(p.frames, o.blocks);

  std::vector<SlabSums> blocks(p.blocks);
  Frame fr;
  Workspace ws;
  for (std::size_t i = 0; i < selected.size(); ++i) {
    dump.read_frame(selected[i], fr);
    accumulate(fr, p.lx, p.ly, p.bin, blocks[block_of(i, p.frames, p.blocks)], ws);
  }
  std::size_t slabs = 0;
  for (const SlabSums& b : blocks) slabs = std::max(slabs, b.size());
  SlabSums total;
  total.grow(slabs);
  for (SlabSums& b : blocks) {
    b.grow(slabs);
    total.frames += b.frames;
    for (std::size_t k = 0; k < slabs; ++k) {
      total.vol_all[k] += b.vol_all[k];
      total.vol_mobile[k] += b.vol_mobile[k];
      total.mass[k] += b.mass[k];
      total.count[k] += b.count[k];
      total.contacts[k] += b.contacts[k];
      for (int q = 0; q < 3; ++q) total.p[k][q] += b.p[k][q];
      for (int q = 0; q < 6; ++q) {
        total.kk[k][q] += b.kk[k][q];
        total.vir[k][q] += b.vir[k][q];
      }
    }
  }
  const auto values = estimate(total, p.lx, p.ly, p.bin, p.angle_deg, p.g);
  std::vector<std::vector<std::vector<double>>> per_block;
  for (const SlabSums& b : blocks) per_block.push_back(estimate(b, p.lx, p.ly, p.bin, p.angle_deg, p.g));

  p.names.push_back("z");
  std::vector<double> z(slabs);
  for (std::size_t k = 0; k < slabs; ++k) z[k] = (static_cast<double>(k) + 0.5) * p.bin;
  p.columns.push_back(z);
  for (std::size_t c = 0; c < kValueColumns.size(); ++c) {
    p.names.push_back(kValueColumns[c]);
    p.columns.push_back(values[c]);
    std::vector<double> err(slabs, kNaN), est(p.blocks);
    for (std::size_t k = 0; k < slabs; ++k) {
      for (std::size_t b = 0; b < p.blocks; ++b) est[b] = per_block[b][c][k];
      err[k] = block_error(est);
    }
    p.names.push_back(kValueColumns[c] + "_err");
    p.columns.push_back(err);
  }

  // Momentum balance over the bulk: centre >= 1 d above the base, phi >= half its maximum.
  const auto& phi = p.column("phi");
  double phi_max = 0.0;
  for (double v : phi) phi_max = std::max(phi_max, v);
  double num_xz = 0, den_xz = 0, num_zz = 0, den_zz = 0;
  const auto &sxz = p.column("sxz"), &szz = p.column("szz"), &bxz = p.column("balance_xz"),
             &bzz = p.column("balance_zz"), &grains = p.column("grains");
  for (std::size_t k = 0; k < slabs; ++k) {
    if (z[k] < 1.0 || phi[k] < 0.5 * phi_max || !(grains[k] > 0)) continue;
    ++p.residual_slabs;
    num_xz += std::abs(sxz[k] - bxz[k]);
    den_xz += std::abs(bxz[k]);
    num_zz += std::abs(szz[k] - bzz[k]);
    den_zz += std::abs(bzz[k]);
  }
  p.residual_xz = den_xz > 0 ? num_xz / den_xz : kNaN;
  p.residual_zz = den_zz > 0 ? num_zz / den_zz : kNaN;
  return p;
}

void write_profiles_csv(const Profiles& p, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw InputError(path + ": cannot write the profiles (is the folder writable?)");
  out << "# window [" << fmt(p.from) << ", " << fmt(p.to) << "] tau (" << p.from_rule << "); frames used: " << p.frames
      << " (steps " << p.first_step << ".." << p.last_step << ", t = " << fmt(p.first_time) << ".." << fmt(p.last_time)
      << "); bin: " << fmt(p.bin) << " d; blocks: " << p.blocks << "; gdot: " << kGdotMethod << "\n";
  out << "# grains: diameter 1, mass 1 (the dump has no radius), rho_p = 6/pi; phi: exact sphere-slab volume, "
         "all grains; v, T, coordination, stress: mobile grains by centre; T = <|v - vbar|^2>/3; "
         "coordination: overlapping neighbours (frozen included) per grain; stress (paper eq. 7): normal "
         "components compression positive (P_aa, as dumped: the virial sum_j r_ij F_ij / 2, r_ij = x_i - x_j, is "
         "positive for repulsion), shear components sxy sxz syz = -P_ab so that the stress resisting downhill flow "
         "is positive (sxz/szz = tan(theta) in steady flow), contact part (W^ab + W^ba)/2 of the dumped virial, kinetic part with the time-averaged slab "
         "velocity; _err: std of block estimates / sqrt(blocks)\n";
  out << "# momentum balance (theta = " << fmt(p.angle_deg) << " deg, g = " << fmt(p.g)
      << "): balance_zz = rho_p g cos(theta) int_z^top phi_mobile, balance_xz = rho_p g sin(theta) int_z^top "
         "phi_mobile (int: piecewise-constant phi, half the own slab); relative residual sum|s - balance| / "
         "sum|balance| over "
      << p.residual_slabs << " bulk slabs (z >= 1, phi >= phi_max/2): xz " << fmt(p.residual_xz) << ", zz "
      << fmt(p.residual_zz) << "\n";
  for (std::size_t c = 0; c < p.names.size(); ++c) out << (c ? "," : "") << p.names[c];
  out << "\n";
  for (std::size_t k = 0; k < p.slabs(); ++k) {
    for (std::size_t c = 0; c < p.columns.size(); ++c) out << (c ? "," : "") << fmt(p.columns[c][k]);
    out << "\n";
  }
  out.flush();
  if (!out) throw InputError(path + ": error while writing the profiles (disk full?)");
}

}  // namespace plugflow::analysis
