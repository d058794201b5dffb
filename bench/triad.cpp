// STREAM-style triad a[i] = b[i] + s * c[i]: the memory bandwidth the benchmark compares
// culm's bytes per element-step with, measured in the same run (bench/bench.py).
//
//   triad [--threads N] [--mib M] [--repeats R]
//
// M: MiB per array (3 arrays; default 256, far beyond any cache; a few MiB measures the
// last-level cache instead). Prints one JSON line: {"threads", "mib", "gb_per_s"} with
// gb_per_s = 24 bytes per index (two reads, one write; write-allocate not counted, as
// STREAM) / best time of R repeats.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>
#ifdef _OPENMP
#include <omp.h>
#endif

int main(int argc, char** argv) {
  int threads = 1, repeats = 10;
  double mib = 256;
  for (int k = 1; k + 1 < argc; k += 2) {
    if (!std::strcmp(argv[k], "--threads")) threads = std::atoi(argv[k + 1]);
    else if (!std::strcmp(argv[k], "--mib")) mib = std::atof(argv[k + 1]);
    else if (!std::strcmp(argv[k], "--repeats")) repeats = std::atoi(argv[k + 1]);
    else { std::fprintf(stderr, "triad: unknown option %s\n", argv[k]); return 2; }
  }
  if (threads < 1 || repeats < 1 || !(mib > 0)) { std::fprintf(stderr, "triad: bad option value\n"); return 2; }
#ifdef _OPENMP
  omp_set_num_threads(threads);
#endif
  const long n = static_cast<long>(mib * 1024 * 1024 / sizeof(double));
  double* a = static_cast<double*>(std::malloc(n * sizeof(double)));
  double* b = static_cast<double*>(std::malloc(n * sizeof(double)));
  double* c = static_cast<double*>(std::malloc(n * sizeof(double)));
  if (!a || !b || !c) { std::fprintf(stderr, "triad: out of memory\n"); return 2; }
  // first touch by the threads that use the pages
#pragma omp parallel for schedule(static)
  for (long i = 0; i < n; ++i) { a[i] = 0; b[i] = 1.0 + 1e-9 * i; c[i] = 2.0; }
  const double s = 3.0;
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel for schedule(static)
    for (long i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::min(best, t);
  }
  double check = 0;
  for (long i = 0; i < n; i += 4096) check += a[i];
  std::printf("{\"threads\": %d, \"mib\": %g, \"gb_per_s\": %.3f, \"check\": %.6g}\n", threads, mib,
              24.0 * n / best / 1e9, check);
  std::free(a); std::free(b); std::free(c);
  return 0;
}
