#pragma once
// Eight doubles as one value (GCC vector extensions), for the force kernel:
// one lane per grain of a group of 8 consecutive store indices. Arithmetic
// is written with the ordinary operators; the few things the extensions do
// not have (gather, reciprocal square roots, exp, FMA, any-lane tests) are
// here, as AVX-512 intrinsics where the target has them and as lane loops
// everywhere else. Loads, gathers and masks give the same results either
// way; the square roots do not (an estimate and Newton steps against an
// exact 1 / sqrt: see rsqrt()), so a portable build differs in the last bits.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace plugflow::simd8 {

inline constexpr int kLanes = 8;

using V = double __attribute__((vector_size(64)));          // 8 doubles
using M = std::int64_t __attribute__((vector_size(64)));    // 8 lane masks: -1 true, 0 false (or 8 int64)
using I = std::uint32_t __attribute__((vector_size(32)));   // 8 indices
using U8 = std::uint8_t __attribute__((vector_size(8)));    // 8 flags
using F = float __attribute__((vector_size(32)));           // 8 floats

inline V broadcast(double x) { return V{} + x; }
// With AVX-512 as double loads and stores, not as memcpy's bytes: a byte
// store may alias any pointer, so the compiler would reload every array's
// data pointer after it.
inline V load(const double* p) {
#if defined(__AVX512F__)
  return reinterpret_cast<V>(_mm512_loadu_pd(p));
#else
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
#endif
}
inline void store(double* p, V v) {
#if defined(__AVX512F__)
  _mm512_storeu_pd(p, reinterpret_cast<__m512d>(v));
#else
  std::memcpy(p, &v, sizeof v);
#endif
}
inline M load(const std::int64_t* p) {
  M v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline void store(std::int64_t* p, M v) { std::memcpy(p, &v, sizeof v); }
inline I load(const std::uint32_t* p) {
  I v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline V load_widened(const float* p) {  // 8 floats as doubles (exact)
#if defined(__AVX512F__)
  return reinterpret_cast<V>(_mm512_cvtps_pd(_mm256_loadu_ps(p)));  // one vcvtps2pd: GCC's conversion takes four
#else
  F v;
  std::memcpy(&v, p, sizeof v);
  return __builtin_convertvector(v, V);
#endif
}
inline U8 load8(const std::uint8_t* p) {
  U8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline void store(std::uint8_t* p, U8 v) { std::memcpy(p, &v, sizeof v); }
inline M widen(I v) { return __builtin_convertvector(v, M); }
inline U8 narrow(M v) { return __builtin_convertvector(v, U8); }
inline M widen(U8 v) {
#if defined(__AVX512F__)
  // One vpmovzxbq: GCC lowers the generic conversion to about 25 scalar
  // instructions (byte extractions and inserts).
  long long b;
  std::memcpy(&b, &v, sizeof v);
  return reinterpret_cast<M>(_mm512_cvtepu8_epi64(_mm_cvtsi64_si128(b)));
#else
  return __builtin_convertvector(v, M);
#endif
}

inline V gather(const double* base, I index) {
#if defined(__AVX512F__)
  return _mm512_i32gather_pd(reinterpret_cast<__m256i>(index), base, 8);
#else
  V v;
  for (int l = 0; l < kLanes; ++l) v[l] = base[index[l]];
  return v;
#endif
}

// Records of 3 doubles (a, b, c), one per grain, back to back: the
// partners' positions and velocities as the force kernel reads them.
// gather3 takes the records at base + 3 index[l] as three lane vectors, by
// 8 loads of 256 bits (each reads the next record's a too, unused: a
// buffer holds one double past its last record) and a transpose instead of
// three gathers (AMD Zen 5 issues one 8-double gather per about 14 cycles,
// build/bench/machine_peak; this is 8 loads and 7 shuffles). The indices
// are read from memory one by one (as scalars: extracting them from a
// vector register costs a shuffle and a move each). put3 writes 8 lanes as
// the 8 consecutive records at base (64-byte aligned): 3 stores. The same
// values as gathers from three arrays, bit for bit.
constexpr std::size_t kRecord = 3;

inline void gather3(const double* base, const std::uint32_t* index, V& a, V& b, V& c) {
#if defined(__AVX512F__)
  const auto at = [base](std::uint32_t j) { return base + kRecord * static_cast<std::size_t>(j); };
  const auto pair = [&](int lo, int hi) {
    return _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(at(index[lo]))), _mm256_loadu_pd(at(index[hi])),
                              1);
  };
  const __m512d r04 = pair(0, 4), r15 = pair(1, 5), r26 = pair(2, 6), r37 = pair(3, 7);
  const __m512d t0 = _mm512_unpacklo_pd(r04, r15);  // a0 a1 c0 c1 | a4 a5 c4 c5
  const __m512d t1 = _mm512_unpackhi_pd(r04, r15);  // b0 b1 .  .  | b4 b5 .  .
  const __m512d t2 = _mm512_unpacklo_pd(r26, r37);  // a2 a3 c2 c3 | a6 a7 c6 c7
  const __m512d t3 = _mm512_unpackhi_pd(r26, r37);
  const __m512i first = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13), second = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
  a = reinterpret_cast<V>(_mm512_permutex2var_pd(t0, first, t2));
  b = reinterpret_cast<V>(_mm512_permutex2var_pd(t1, first, t3));
  c = reinterpret_cast<V>(_mm512_permutex2var_pd(t0, second, t2));
#else
  for (int l = 0; l < kLanes; ++l) {
    const std::size_t r = kRecord * static_cast<std::size_t>(index[l]);
    a[l] = base[r];
    b[l] = base[r + 1];
    c[l] = base[r + 2];
  }
#endif
}

inline void put3(double* base, V a, V b, V c) {
#if defined(__AVX512F__)
  const __m512d za = reinterpret_cast<__m512d>(a), zb = reinterpret_cast<__m512d>(b), zc = reinterpret_cast<__m512d>(c);
  // a and b to their places (a: 0-7, b: 8-15; 0 where c goes), then c.
  const auto record_part = [&](__m512i ab, __mmask8 c_lanes, __m512i from_c) {
    return _mm512_mask_permutexvar_pd(_mm512_permutex2var_pd(za, ab, zb), c_lanes, from_c, zc);
  };
  _mm512_store_pd(base, record_part(_mm512_setr_epi64(0, 8, 0, 1, 9, 0, 2, 10), 0x24,     // a0 b0 c0 a1 b1 c1 a2 b2
                                    _mm512_setr_epi64(0, 0, 0, 0, 0, 1, 0, 0)));
  _mm512_store_pd(base + 8, record_part(_mm512_setr_epi64(0, 3, 11, 0, 4, 12, 0, 5), 0x49,  // c2 a3 b3 c3 a4 b4 c4 a5
                                        _mm512_setr_epi64(2, 0, 0, 3, 0, 0, 4, 0)));
  _mm512_store_pd(base + 16, record_part(_mm512_setr_epi64(13, 0, 6, 14, 0, 7, 15, 0), 0x92,  // b5 c5 a6 b6 c6 a7 b7 c7
                                         _mm512_setr_epi64(0, 5, 0, 0, 6, 0, 0, 7)));
#else
  for (int l = 0; l < kLanes; ++l) {
    base[kRecord * l] = a[l];
    base[kRecord * l + 1] = b[l];
    base[kRecord * l + 2] = c[l];
  }
#endif
}

// load3 reads the 8 consecutive records at base (64-byte aligned) as three
// lane vectors: put3 undone, 3 loads and 6 shuffles.
inline void load3(const double* base, V& a, V& b, V& c) {
#if defined(__AVX512F__)
  const __m512d r0 = _mm512_load_pd(base), r1 = _mm512_load_pd(base + 8), r2 = _mm512_load_pd(base + 16);
  // r0 = a0 b0 c0 a1 b1 c1 a2 b2, r1 = c2 a3 b3 c3 a4 b4 c4 a5, r2 = b5 c5 a6 b6 c6 a7 b7 c7
  const auto lanes_of = [&](__m512i from_r0_r1, __mmask8 r2_lanes, __m512i from_r2) {
    return reinterpret_cast<V>(
        _mm512_mask_permutexvar_pd(_mm512_permutex2var_pd(r0, from_r0_r1, r1), r2_lanes, from_r2, r2));
  };
  a = lanes_of(_mm512_setr_epi64(0, 3, 6, 9, 12, 15, 0, 0), 0xC0, _mm512_setr_epi64(0, 0, 0, 0, 0, 0, 2, 5));
  b = lanes_of(_mm512_setr_epi64(1, 4, 7, 10, 13, 0, 0, 0), 0xE0, _mm512_setr_epi64(0, 0, 0, 0, 0, 0, 3, 6));
  c = lanes_of(_mm512_setr_epi64(2, 5, 8, 11, 14, 0, 0, 0), 0xE0, _mm512_setr_epi64(0, 0, 0, 0, 0, 1, 4, 7));
#else
  for (int l = 0; l < kLanes; ++l) {
    a[l] = base[kRecord * l];
    b[l] = base[kRecord * l + 1];
    c[l] = base[kRecord * l + 2];
  }
#endif
}

// 1 / sqrt(x) to about 1 ulp, without the divider: with AVX-512, the
// 14-bit estimate and two Newton steps (error ~ 2^-56 plus round-off: a
// few ulp, not correctly rounded, but the same bits for the same x, so the
// two slots of a pair still agree); elsewhere 1 / sqrt. Used where the
// divider's latency would bind (the pair distance, the Coulomb scale).
inline V rsqrt(V x) {
#if defined(__AVX512F__)
  V y = _mm512_rsqrt14_pd(x);
  y = y * (1.5 - 0.5 * x * y * y);
  y = y * (1.5 - 0.5 * x * y * y);
  return y;
#else
  for (int l = 0; l < kLanes; ++l) x[l] = 1.0 / std::sqrt(x[l]);
  return x;
#endif
}
// 1 / sqrt(x) within a relative 2^-14 (AVX-512's estimate; elsewhere
// 1 / sqrt): for bounds that allow for it.
inline V rsqrt_estimate(V x) {
#if defined(__AVX512F__)
  return _mm512_rsqrt14_pd(x);
#else
  for (int l = 0; l < kLanes; ++l) x[l] = 1.0 / std::sqrt(x[l]);
  return x;
#endif
}
// a * b + c rounded once, whatever the optimiser does with the code
// around it (GCC's contraction of a * b + c into an FMA depends on the rest
// of the function: a product used twice is not fused). For arithmetic that
// two code paths must do bit for bit alike (integrator.cpp).
inline V fma(V a, V b, V c) {
#if defined(__AVX512F__)
  return _mm512_fmadd_pd(a, b, c);
#else
  for (int l = 0; l < kLanes; ++l) c[l] = std::fma(a[l], b[l], c[l]);
  return c;
#endif
}
inline double fma(double a, double b, double c) { return std::fma(a, b, c); }

// sqrt(x) and 1 / sqrt(x), each within about half an ulp of the correctly
// rounded value (as LAMMPS's sqrt and 1 / r, to the last bit in most
// cases), without the divider: the 14-bit estimate and one Newton step (28
// bits), then a Markstein correction of x y (the residual x - r^2 is exact
// in one FMA) and a Newton step for the reciprocal of r, each of which
// squares the relative error.
inline void sqrt_and_inverse(V x, V& r, V& inverse) {
#if defined(__AVX512F__)
  V y = _mm512_rsqrt14_pd(x);  // 14 bits; one Newton step: 28; the corrections below square the error again
  y = y * (1.5 - 0.5 * x * y * y);
#else
  const V y = rsqrt(x);
#endif
  const V r0 = x * y;
  r = fma(0.5 * y, fma(-r0, r0, x), r0);
  inverse = fma(y, fma(-r, y, broadcast(1.0)), y);
}

inline V abs(V x) { return reinterpret_cast<V>(reinterpret_cast<M>(x) & INT64_MAX); }
inline V select(M m, V a, V b) { return m ? a : b; }
inline V max(V a, V b) { return a > b ? a : b; }

// Bit l set where lane l of m is true.
inline unsigned bits(M m) {
#if defined(__AVX512F__)
  return _mm512_test_epi64_mask(reinterpret_cast<__m512i>(m), reinterpret_cast<__m512i>(m));
#else
  unsigned b = 0;
  for (int l = 0; l < kLanes; ++l) b |= (m[l] != 0 ? 1u : 0u) << l;
  return b;
#endif
}
inline bool any(M m) { return bits(m) != 0; }

// e^r for |r| <= ln 2 / 2: the degree-13 Taylor polynomial, by Estrin's
// scheme in explicit FMAs (products of r^2, r^4, r^8 with pairs of terms:
// 6 steps deep instead of Horner's 13, the same terms), its last two steps
// 1 + r (1 + r q) as Horner's, which keeps the result within 1 ulp.
inline V exp_reduced(V r) {
  const V r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
  const auto pair = [&](double hi, double lo) { return fma(broadcast(hi), r, broadcast(lo)); };
  const V q01 = pair(1.0 / 6.0, 0.5), q23 = pair(1.0 / 120.0, 1.0 / 24.0), q45 = pair(1.0 / 5040.0, 1.0 / 720.0),
          q67 = pair(1.0 / 362880.0, 1.0 / 40320.0), q89 = pair(1.0 / 39916800.0, 1.0 / 3628800.0),
          q1011 = pair(1.0 / 6227020800.0, 1.0 / 479001600.0);
  const V q = fma(fma(q1011, r2, q89), r8, fma(fma(q67, r2, q45), r4, fma(q23, r2, q01)));  // sum r^i / (i + 2)!
  return fma(fma(q, r, broadcast(1.0)), r, broadcast(1.0));
}

// e^x to about 1 ulp (Cody-Waite reduction x = k ln 2 + r, |r| <= ln 2 / 2,
// exp_reduced(r), then 2^k from the exponent bits); 0 below -708. Not
// glibc's exp bit for bit, but the same bits for the same x on every call,
// whatever the other lanes hold: where every lane has k = 0 (|x| < ln 2 / 2,
// as the cohesive well's -delta^2 / ell^2 in contact) the reduction is
// exact (r = x, 2^k = 1) and is left out, which gives the same bits
// (tests/test_simd8_exp.cpp). The fast path and Estrin's scheme made the
// paper's cohesive chute 5 to 8% faster (bench/README.md, session 26).
inline V exp(V x) {
  const V shifter = broadcast(0x1.8p52);
  const V k0 = fma(x, broadcast(1.4426950408889634), shifter) - shifter;  // nearest integer to x / ln 2
  if (!any(k0 != 0.0)) return exp_reduced(x);
  const V xc = x < -708.0 ? -708.0 : (x > 709.0 ? 709.0 : x);
  const V k = fma(xc, broadcast(1.4426950408889634), shifter) - shifter;
  const V r = fma(k, broadcast(-1.9082149292705877e-10), fma(k, broadcast(-0.693147180369123816490), xc));
  const M bits = (__builtin_convertvector(k, M) + 1023) << 52;
  const V e = exp_reduced(r) * reinterpret_cast<V>(bits);
  return x < -708.0 ? V{} : e;
}
inline double exp(double x) { return std::exp(x); }

inline double min(V v) {  // the smallest lane (none NaN)
#if defined(__AVX512F__)
  return _mm512_reduce_min_pd(v);
#else
  double m = v[0];
  for (int l = 1; l < kLanes; ++l) m = v[l] < m ? v[l] : m;
  return m;
#endif
}
inline double sum(V v) {  // lane order, for the per-group tallies
  double s = 0.0;
  for (int l = 0; l < kLanes; ++l) s += v[l];
  return s;
}

// The same helpers on plain doubles, so that a contact law written once
// runs on either (engine/laws).
inline double select(bool m, double a, double b) { return m ? a : b; }
inline double rsqrt(double x) { return 1.0 / std::sqrt(x); }
inline double abs(double x) { return std::fabs(x); }

}  // namespace plugflow::simd8
