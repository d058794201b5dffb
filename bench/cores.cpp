// Arithmetic speed of each CPU this process may run on, alone and all at once: what a
// compute-bound kernel (culm's bonds in cache) can gain from a second thread on this
// machine, measured in the same run as the benchmark (bench/bench.py). On a virtual
// machine the CPUs need not be equal, nor independent of each other.
//
//   cores [--seconds S]
//
// The work: 8 independent chains x = x * m + c of 4 doubles each (the vector width of the
// AVX2 kernels), in GCC vector types: no memory traffic, no fused multiply-add. Each CPU
// runs it pinned, first one at a time, then every CPU at once (one thread each). Prints one
// JSON line: {"cpus": [...], "alone_gflops": [...], "together_gflops": [...]}, 2 flops per
// multiply-add lane.
#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

namespace {
typedef double V4 __attribute__((vector_size(32)));

// Multiply-adds of 8 chains for `rounds` rounds; returns a value that depends on all.
__attribute__((noinline)) double chains(long rounds, double seed) {
  V4 x[8];
  for (int k = 0; k < 8; ++k) x[k] = V4{} + (seed + 1e-3 * k);
  const V4 m = V4{} + 0.999999999, c = V4{} + 1e-9;
  for (long r = 0; r < rounds; ++r)
    for (int k = 0; k < 8; ++k) x[k] = x[k] * m + c;
  double s = 0;
  for (int k = 0; k < 8; ++k) s += x[k][0] + x[k][3];
  return s;
}

bool pin(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return pthread_setaffinity_np(pthread_self(), sizeof set, &set) == 0;
}

// Gflop/s of the chains on this thread over about `seconds`.
double rate(double seconds, double& sink) {
  long rounds = 1 << 16;
  for (;;) {
    const auto t0 = std::chrono::steady_clock::now();
    sink += chains(rounds, sink * 1e-300 + 1.0);
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (t >= seconds) return 2.0 * 8 * 4 * static_cast<double>(rounds) / t / 1e9;
    rounds *= t > 0 ? std::max(2L, static_cast<long>(1.2 * seconds / t)) : 16;
  }
}
}  // namespace

int main(int argc, char** argv) {
  double seconds = 0.5;
  for (int k = 1; k + 1 < argc; k += 2) {
    if (!std::strcmp(argv[k], "--seconds")) seconds = std::atof(argv[k + 1]);
    else { std::fprintf(stderr, "cores: unknown option %s\n", argv[k]); return 2; }
  }
  if (!(seconds > 0)) { std::fprintf(stderr, "cores: bad option value\n"); return 2; }
  cpu_set_t allowed;
  if (sched_getaffinity(0, sizeof allowed, &allowed) != 0) { std::perror("cores: sched_getaffinity"); return 2; }
  std::vector<int> cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &allowed)) cpus.push_back(c);
  double sink = 0;
  std::vector<double> alone, together(cpus.size());
  for (int c : cpus) {
    double s = 0, r = 0;
    std::thread t([&] { if (pin(c)) r = rate(seconds, s); });
    t.join();
    alone.push_back(r);
    sink += s;
  }
  std::atomic<int> ready{0};
  std::vector<double> sinks(cpus.size());
  std::vector<std::thread> team;
  for (std::size_t k = 0; k < cpus.size(); ++k)
    team.emplace_back([&, k] {
      const bool pinned = pin(cpus[k]);
      ready.fetch_add(1);
      while (ready.load() < static_cast<int>(cpus.size())) {}   // start together
      if (pinned) together[k] = rate(seconds, sinks[k]);
    });
  for (auto& t : team) t.join();
  const auto list = [](const auto& v, const char* f) {
    std::string s = "[";
    for (std::size_t k = 0; k < v.size(); ++k) {
      char b[32];
      std::snprintf(b, sizeof b, f, static_cast<double>(v[k]));
      s += (k ? ", " : "") + std::string(b);
    }
    return s + "]";
  };
  for (double s : sinks) sink += s;
  std::printf("{\"cpus\": %s, \"alone_gflops\": %s, \"together_gflops\": %s, \"check\": %.3g}\n",
              list(cpus, "%.0f").c_str(), list(alone, "%.3f").c_str(), list(together, "%.3f").c_str(), sink);
  return 0;
}
