#pragma once
// Height profiles of a run (SPEC 4): volume fraction, velocity, shear rate,
// granular temperature, coordination and stress in slabs of `bin` from the
// base (z = 0) up to the top of the highest grain, averaged over the frames
// of a time window, with block-averaged standard errors and the momentum
// balance against the weight of the grains above.
//
// Conventions (written into the CSV header too):
//  - Grains have diameter 1 and mass 1 (SPEC 1): the dump has no radius or
//    mass. rho_p = 6/pi.
//  - Slab k covers [k bin, (k+1) bin); z is its centre. Rows run up to the
//    slab holding the top (z + 0.5) of the highest grain of the window.
//  - phi: grain volume in the slab by exact sphere-slab intersection (all
//    grains, frozen ones included), over the slab volume lx ly bin, averaged
//    over frames.
//  - vx, vy, vz: mass-weighted over the mobile grains whose centre lies in
//    the slab, over all frames of the window: vbar = sum m v / sum m.
//  - gdot = d vx / dz: least-squares slope of vx against z over 5 slabs
//    (k-2 .. k+2; fewer at the ends and next to empty slabs, at least 2).
//  - T = <|v - vbar(z)|^2> / 3, mass-weighted, vbar the time-averaged slab
//    velocity (the same vbar as the kinetic stress).
//  - coordination: mean number of overlapping neighbours (centre distance
//    < 1, frozen neighbours included) per mobile grain of the slab.
//  - stress, paper eq. 7: the pressure tensor
//      P_ab = (1/V) sum_i [ W_i^ab + m (v_i^a - vbar^a)(v_i^b - vbar^b) ]
//    over the mobile grains with centre in the slab and the frames, V = slab
//    volume times frames; W_i = sum_j r_ij (x) F_ij / 2 is the dumped virial
//    (r_ij = x_i - x_j, F_ij the force on i from j: positive on the diagonal
//    for repulsion, so P is compression positive as dumped). The contact
//    part is symmetrised, (W^ab + W^ba)/2. The kinetic part follows from sums
//    of m v and m v v: sum m (v - vbar)(v - vbar) = sum m v v - M vbar vbar.
//    Reported: normal components sxx syy szz = P_aa (compression positive);
//    shear components sxy sxz syz = -P_ab. Why: in downhill (+x) flow the
//    grains below hold back those above, so P_xz < 0 (as P_xy = -eta gdot in
//    any shear flow); the flipped sign makes the shear stress positive, so
//    that sxz / szz = tan(theta) and the SPEC 4 balance
//    sigma_xz = rho_p g sin(theta) int phi hold as written, and the
//    rheology fits (sigma = kappa gdot^2 + beta gdot) see positive stress.
//    sxz_kin, sxz_con, szz_kin, szz_con: the two parts, same signs.
//  - momentum balance: with Wt(z) = rho_p g int_z^top phi_mobile dz' (phi of
//    the mobile grains, piecewise constant per slab, half of the own slab),
//    steady flow gives balance_zz = Wt cos(theta), balance_xz = Wt sin(theta):
//    what szz and sxz should equal.
//  - errors: the window's frames are split into `blocks` consecutive blocks
//    (fewer if fewer frames); every column is estimated from each block on
//    its own; _err = std of the block estimates / sqrt(blocks) (NaN with
//    fewer than 2 blocks).
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "analysis/dump_reader.hpp"

namespace plugflow::analysis {

struct ProfileOptions {
  std::optional<double> from, to;  // window in tau; default: from the tilt, to the end
  double bin = 1.0;                // slab thickness, d (> 0)
  std::size_t blocks = 5;          // blocks for the error bars (>= 1)
  double angle_deg = 0.0;          // tilt, for the momentum balance
  double g = 1.0;                  // gravity, for the momentum balance
};

struct Profiles {
  // Window actually used.
  double from = 0.0, to = 0.0;      // requested bounds (to = +inf when open)
  std::string from_rule;            // how `from` was chosen (for the header)
  std::size_t frames = 0;           // frames in the window
  std::int64_t first_step = 0, last_step = 0;
  double first_time = 0.0, last_time = 0.0;
  std::size_t blocks = 0;           // blocks used
  double bin = 1.0, lx = 0.0, ly = 0.0;
  double angle_deg = 0.0, g = 1.0;
  // Columns in CSV order: z, then every value column followed by its _err
  // twin (balance columns included).
  std::vector<std::string> names;
  std::vector<std::vector<double>> columns;  // columns[c][slab]
  // Momentum balance over the bulk slabs (centre >= 1 d above the base and
  // phi >= half its maximum): sum |s - balance| / sum |balance|.
  double residual_xz = 0.0, residual_zz = 0.0;
  std::size_t residual_slabs = 0;

  std::size_t slabs() const { return columns.empty() ? 0 : columns[0].size(); }
  // The column called `name`; throws std::out_of_range if there is none.
  const std::vector<double>& column(const std::string& name) const;
};

// Describes the derivative used for gdot, for headers and docs.
extern const char* const kGdotMethod;

// Computes the profiles, reading the window's frames one at a time. Throws
// InputError when the window holds no frames (the message names the dump,
// the window and the frames the dump has) or an option is out of range.
Profiles compute_profiles(const DumpReader& dump, const ProfileOptions& options);

// Exact volume of a sphere of radius r centred at height zc between the
// planes z = a and z = b (a <= b).
double sphere_slab_volume(double zc, double r, double a, double b);

// Writes the profiles as CSV: '#' comment lines (window, frames, bin,
// derivative method, conventions, momentum-balance residual), then the
// header row and one row per slab. NaN is written as "nan".
void write_profiles_csv(const Profiles& p, const std::string& path);

}  // namespace plugflow::analysis
