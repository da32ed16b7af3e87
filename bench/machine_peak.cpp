// The machine's peaks that bound the force kernel (bench/README.md, "How far
// from the hardware"): the clock, AVX-512 FMA throughput, vector gathers from
// an L1- and an L2-sized array, the latency of a vector sqrt / div, and the
// memory bandwidth of a triad on 1 and 2 threads, from a 12 MiB (L3) and a
// 256 MiB (memory) working set.
//
//   build/bench/machine_peak
//
// Needs a build for a CPU with AVX-512 (PLUGFLOW_NATIVE=ON on such a CPU).
#ifndef __AVX512F__
#include <cstdio>
int main() {
  std::puts("machine_peak: built without AVX-512 (PLUGFLOW_NATIVE=OFF or an older CPU): nothing to measure");
  return 0;
}
#else
#include <immintrin.h>
#include <omp.h>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdint>
#include <vector>
#include <random>
static double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
int main() {
  // 0. The clock: a chain of dependent 64-bit imul, 3 cycles each on Intel
  // cores since Sandy Bridge (the FMA rate below is per cycle only if the
  // clock is known; a virtual machine does not report it).
  {
    std::uint64_t x = 3; const long n = 400000000; double t0 = now();
    for (long i = 0; i < n; i += 8) {
      asm volatile("imul %0, %0\n imul %0, %0\n imul %0, %0\n imul %0, %0\n"
                   "imul %0, %0\n imul %0, %0\n imul %0, %0\n imul %0, %0\n" : "+r"(x));
    }
    double t = now() - t0;
    printf("clock: %.2f GHz (dependent imul at 3 cycles, %.2f G/s) (%llu)\n", 3 * n / t / 1e9, n / t / 1e9,
           static_cast<unsigned long long>(x & 1));
  }
  // 1. FMA throughput: 16 independent zmm accumulators.
  {
    __m512d a0=_mm512_set1_pd(1),a1=a0,a2=a0,a3=a0,a4=a0,a5=a0,a6=a0,a7=a0,a8=a0,a9=a0,a10=a0,a11=a0,a12=a0,a13=a0,a14=a0,a15=a0;
    const __m512d m=_mm512_set1_pd(0.9999999), c=_mm512_set1_pd(1e-7);
    const long n=200000000; double t0=now();
    for(long i=0;i<n;i++){
#define F(x) x=_mm512_fmadd_pd(x,m,c);
      F(a0)F(a1)F(a2)F(a3)F(a4)F(a5)F(a6)F(a7)F(a8)F(a9)F(a10)F(a11)F(a12)F(a13)F(a14)F(a15)
      asm volatile("" : "+v"(a0),"+v"(a1),"+v"(a2),"+v"(a3),"+v"(a4),"+v"(a5),"+v"(a6),"+v"(a7));
      asm volatile("" : "+v"(a8),"+v"(a9),"+v"(a10),"+v"(a11),"+v"(a12),"+v"(a13),"+v"(a14),"+v"(a15));
    }
    double t=now()-t0; __m512d s=_mm512_add_pd(a0,a15);
    printf("fma zmm: %.2f G instr/s = %.1f GFLOP/s per core (%g)\n", n*16/t/1e9, n*16*16/t/1e9, _mm512_reduce_add_pd(s));
  }
  // 2. gather throughput from an L1/L2-resident array (8 doubles per vgatherqpd).
  for (std::size_t kb : {32, 1024}) {
    std::size_t len = kb*1024/8; std::vector<double> data(len, 1.0); std::vector<std::int64_t> idx(4096);
    std::mt19937_64 rng(1); for (auto& v : idx) v = rng() % len;
    __m512d acc0=_mm512_setzero_pd(),acc1=acc0,acc2=acc0,acc3=acc0; const long reps=200000; double t0=now();
    for (long r=0;r<reps;r++) for (int k=0;k<4096;k+=32) {
      acc0=_mm512_add_pd(acc0,_mm512_i64gather_pd(_mm512_loadu_si512(&idx[k]),data.data(),8));
      acc1=_mm512_add_pd(acc1,_mm512_i64gather_pd(_mm512_loadu_si512(&idx[k+8]),data.data(),8));
      acc2=_mm512_add_pd(acc2,_mm512_i64gather_pd(_mm512_loadu_si512(&idx[k+16]),data.data(),8));
      acc3=_mm512_add_pd(acc3,_mm512_i64gather_pd(_mm512_loadu_si512(&idx[k+24]),data.data(),8));
    }
    double t=now()-t0; double g=reps*4096.0/8;
    printf("gather zmm (%zu KiB array): %.2f G gathers/s = %.1f G doubles/s (%g)\n", kb, g/t/1e9, 8*g/t/1e9, _mm512_reduce_add_pd(_mm512_add_pd(_mm512_add_pd(acc0,acc1),_mm512_add_pd(acc2,acc3))));
  }
  // 3. sqrt and div throughput (zmm), independent.
  {
    __m512d x0=_mm512_set1_pd(2),x1=x0,x2=x0,x3=x0; const __m512d one=_mm512_set1_pd(1.0000001);
    const long n=50000000; double t0=now();
    for(long i=0;i<n;i++){ x0=_mm512_sqrt_pd(_mm512_mul_pd(x0,one)); x1=_mm512_sqrt_pd(_mm512_mul_pd(x1,one)); x2=_mm512_div_pd(one,x2); x3=_mm512_div_pd(one,x3);}
    double t=now()-t0;
    printf("sqrt, div zmm latency (dependent chains): %.2f ns per iteration of x = sqrt(x * c) (%g)\n", t/n*1e9, _mm512_reduce_add_pd(_mm512_add_pd(_mm512_add_pd(x0,x1),_mm512_add_pd(x2,x3))));
  }
  // 4. Memory bandwidth: a = b + s c over three arrays (24 B a double moved:
  // two read, one written, counted without the written line's read for
  // ownership), best of 5 sweeps, each thread on its own part (first touch).
  for (const std::size_t mib : {12, 256}) {
    const std::size_t n = mib * (std::size_t{1} << 20) / 24;
    std::vector<double> a(n), b(n), c(n);
    for (const int threads : {1, 2}) {
#pragma omp parallel for num_threads(threads) schedule(static)
      for (std::size_t i = 0; i < n; ++i) { a[i] = 0.0; b[i] = 1.0; c[i] = 2.0; }
      double best = 1e30;
      for (int rep = 0; rep < 5; ++rep) {
        const double t0 = now();
#pragma omp parallel for num_threads(threads) schedule(static)
        for (std::size_t i = 0; i < n; ++i) a[i] = b[i] + 0.5 * c[i];
        best = std::min(best, now() - t0);
      }
      printf("triad %zu MiB, %d thread(s): %.1f GB/s (%g)\n", mib, threads, 24.0 * n / best / 1e9, a[n / 2]);
    }
  }
}
#endif
