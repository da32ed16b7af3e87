// The kernel's record layout (engine/simd8.hpp): put3 writes 8 lanes as 8
// records of 3 doubles, load3 reads them back, gather3 reads any 8 of them;
// all three agree with the plain layout base[3 i + c] bit for bit.
#include <doctest/doctest.h>

#include <cstdint>

#include "engine/aligned_vector.hpp"
#include "engine/simd8.hpp"

using namespace plugflow;

TEST_CASE("simd8 records: put3, load3 and gather3 keep every lane's three values in place") {
  constexpr std::size_t grains = 32;
  AlignedVector<double> records(simd8::kRecord * grains + 1, 0.0);
  auto value = [](std::size_t i, int c) { return 1000.0 * static_cast<double>(i) + c + 0.25; };
  for (std::size_t g0 = 0; g0 < grains; g0 += simd8::kLanes) {
    simd8::V a, b, c;
    for (int l = 0; l < simd8::kLanes; ++l) {
      a[l] = value(g0 + l, 0);
      b[l] = value(g0 + l, 1);
      c[l] = value(g0 + l, 2);
    }
    simd8::put3(records.data() + simd8::kRecord * g0, a, b, c);
  }
  for (std::size_t i = 0; i < grains; ++i)
    for (int c = 0; c < 3; ++c) CHECK(records[simd8::kRecord * i + c] == value(i, c));
  for (std::size_t g0 = 0; g0 < grains; g0 += simd8::kLanes) {
    simd8::V a, b, c;
    simd8::load3(records.data() + simd8::kRecord * g0, a, b, c);
    for (int l = 0; l < simd8::kLanes; ++l) {
      CHECK(a[l] == value(g0 + l, 0));
      CHECK(b[l] == value(g0 + l, 1));
      CHECK(c[l] == value(g0 + l, 2));
    }
  }
  const std::uint32_t index[simd8::kLanes] = {31, 0, 7, 8, 19, 3, 30, 12};
  simd8::V a, b, c;
  simd8::gather3(records.data(), index, a, b, c);
  for (int l = 0; l < simd8::kLanes; ++l) {
    CHECK(a[l] == value(index[l], 0));
    CHECK(b[l] == value(index[l], 1));
    CHECK(c[l] == value(index[l], 2));
  }
}
