// The kernel's vector exp (engine/simd8.hpp), which the cohesive well
// evaluates in every pair in contact: within 1 ulp of e^x, and the same bits
// for the same x whether or not the other lanes let it leave out the range
// reduction (the two slots of a pair must compute exactly opposite forces).
#include <doctest/doctest.h>

#include <cmath>
#include <random>

#include "engine/simd8.hpp"

using namespace plugflow;

namespace {
// |got - e^x| in units of the last place of e^x, against long double's expl
// (64-bit mantissa: its own error is about 1e-3 of a double's ulp).
double ulps(double got, double x) {
  const long double want = expl(static_cast<long double>(x));
  const double w = static_cast<double>(want);
  const double ulp = std::nextafter(w, INFINITY) - w;
  return static_cast<double>(fabsl(static_cast<long double>(got) - want) / ulp);
}
}  // namespace

TEST_CASE("simd8 exp: within 1 ulp of e^x, in the cohesive well and over the whole range") {
  std::mt19937_64 rng(5);
  // [-1, 0]: the well's -delta^2 / ell^2 (cutoff 1); [-0.3, 0.3]: where every
  // lane takes the path without the reduction; [-708, 709]: everything.
  for (const auto& [lo, hi] : {std::pair{-1.0, 0.0}, std::pair{-0.3, 0.3}, std::pair{-708.0, 709.0}}) {
    std::uniform_real_distribution<double> draw(lo, hi);
    double worst = 0.0;
    for (int n = 0; n < 20000; ++n) {
      simd8::V x;
      for (int l = 0; l < simd8::kLanes; ++l) x[l] = draw(rng);
      const simd8::V e = simd8::exp(x);
      for (int l = 0; l < simd8::kLanes; ++l) worst = std::max(worst, ulps(e[l], x[l]));
    }
    CAPTURE(lo);
    CAPTURE(hi);
    CHECK(worst <= 1.0);  // measured 0.93 at most (Horner's form: 0.87)
  }
  const simd8::V e = simd8::exp(simd8::V{0.0, -0.0, 1.0, -1.0, -708.5, -800.0, 1e-300, -1e-300});
  CHECK(e[0] == 1.0);
  CHECK(e[1] == 1.0);
  CHECK(ulps(e[2], 1.0) <= 1.0);
  CHECK(ulps(e[3], -1.0) <= 1.0);
  CHECK(e[4] == 0.0);  // below -708: 0
  CHECK(e[5] == 0.0);
  CHECK(e[6] == 1.0);
  CHECK(e[7] == 1.0);
}

TEST_CASE("simd8 exp: a lane's bits do not depend on the other lanes (the reduction left out or not)") {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> small(-0.34, 0.34), large(-30.0, -0.4);
  for (int n = 0; n < 20000; ++n) {
    simd8::V x;
    for (int l = 0; l < simd8::kLanes; ++l) x[l] = small(rng);
    const simd8::V alone = simd8::exp(x);  // |x| < ln 2 / 2 in every lane: k = 0, no reduction
    for (int far = 0; far < simd8::kLanes; ++far) {
      simd8::V mixed = x;
      mixed[far] = large(rng);  // this lane needs the reduction: the row goes the long way
      const simd8::V e = simd8::exp(mixed);
      for (int l = 0; l < simd8::kLanes; ++l)
        if (l != far) REQUIRE(e[l] == alone[l]);
    }
  }
}
