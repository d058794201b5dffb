// The execution layer's load balance (backend::Balance): a loop's split among the threads
// moves towards equal thread times, for items of uneven cost and threads of unequal speed,
// and every split covers each item exactly once.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>
#include <vector>
#include <algorithm>

#include "backends/backend.hpp"

using culm::backend::Balance;
using culm::backend::Index;

namespace {
/// Times of a synthetic loop: item i costs 1 + a i / n (touching pairs gathered at one end of
/// the range), thread k runs at speed[k] (a slower core).
std::vector<double> thread_times(const Balance& b, Index n, double a, const std::vector<double>& speed) {
  std::vector<double> t(speed.size());
  for (int k = 0; k < static_cast<int>(speed.size()); ++k) {
    Index lo, hi;
    b.range(k, n, lo, hi);
    double c = 0;
    for (Index i = lo; i < hi; ++i) c += 1.0 + a * static_cast<double>(i) / static_cast<double>(n);
    t[k] = c / speed[k];
  }
  return t;
}
}  // namespace

TEST_CASE("Balance: a split refitted to the threads' times gives equal times for uneven items and unequal cores "
          "(2 and 3 threads, to 2 %), and adjacent stretches meet",
          "[backend]") {
  const Index n = 20000;
  for (const std::vector<double>& speed : {std::vector<double>{1.0, 0.8}, std::vector<double>{1.0, 1.0, 0.7}}) {
    Balance b;
    const int p = static_cast<int>(speed.size());
    b.prepare(p);
    REQUIRE(b.threads() == p);
    REQUIRE(b.share(0) == Approx(1.0 / p));
    // items at the end of the range cost 4x those at the start
    std::vector<double> t = thread_times(b, n, 3.0, speed);
    const auto spread = [](const std::vector<double>& v) {
      double lo = v[0], hi = v[0];
      for (double x : v) { lo = std::min(lo, x); hi = std::max(hi, x); }
      return hi / lo - 1.0;
    };
    const double before = spread(t);
    CHECK(before > 0.3);   // the even split is far off: the check below is not trivial
    for (int run = 0; run < 300; ++run) {
      for (int k = 0; k < p; ++k) b.record(k, t[k]);
      b.refit();
      t = thread_times(b, n, 3.0, speed);
    }
    CHECK(spread(t) < 0.02);
    // the stretches tile [0, n)
    Index expect = 0;
    for (int k = 0; k < p; ++k) {
      Index lo, hi;
      b.range(k, n, lo, hi);
      CHECK(lo == expect);
      CHECK(hi > lo);
      expect = hi;
    }
    CHECK(expect == n);
  }
}

TEST_CASE("Balance: one thread's stall moves a boundary by at most 1 % of the range, and unknown times leave it",
          "[backend]") {
  Balance b;
  b.prepare(2);
  b.record(0, 1.0);
  b.record(1, 1000.0);   // thread 1 descheduled for a moment
  b.refit();
  CHECK(b.share(0) == Approx(0.51).margin(1e-12));
  b.record(0, 0.0);      // a thread that did not report
  b.record(1, 1.0);
  b.refit();
  CHECK(b.share(0) == Approx(0.51).margin(1e-12));
  b.prepare(3);          // another thread count: an even split again
  CHECK(b.share(1) == Approx(1.0 / 3.0));
}

TEST_CASE("parallel_for and parallel_reduce with a Balance visit each index exactly once, however the split moved",
          "[backend]") {
  const Index n = 100000;
  Balance b;
  std::vector<int> hits(static_cast<std::size_t>(n), 0);
  int* h = hits.data();
  for (int run = 0; run < 50; ++run) {
    // items with higher index cost more: the split moves between runs
    culm::backend::parallel_for("test::balance", n, [=](Index i) {
      double s = 0;
      for (Index m = 0; m < i / 5000; ++m) s += std::sqrt(static_cast<double>(m + i));
      h[i] += 1 + (s < 0 ? 1 : 0);
    }, 1, &b);
  }
  Index wrong = 0;
  for (Index i = 0; i < n; ++i) wrong += hits[i] != 50;
  CHECK(wrong == 0);
  Index mx = -1;
  culm::backend::parallel_reduce("test::balance_max", n, [=](Index i, Index& m) { if (i > m) m = i; },
                                 culm::backend::Max<Index>(mx), 1, &b);
  CHECK(mx == n - 1);
  if (culm::backend::concurrency() >= 2 && std::string(culm::backend::name()) == "openmp") CHECK(b.threads() >= 2);
}

TEST_CASE("parallel_max_then: each item of both loops once, the second loop after all of the first, the largest "
          "value of both",
          "[backend]") {
  // The sweep's stretches, then its deferred blocks: dealt to whichever thread asks, so an
  // item of the second loop of uneven cost may run on any thread, but only after the barrier.
  const Index n1 = 20000, n2 = 37;
  std::vector<int> first(static_cast<std::size_t>(n1), 0), second(static_cast<std::size_t>(n2), 0);
  std::vector<Index> seen(static_cast<std::size_t>(n2), -1);
  int* f = first.data();
  int* s = second.data();
  Index* sn = seen.data();
  for (int run = 0; run < 20; ++run) {
    double mx = -1;
    culm::backend::parallel_max_then(
        "test::max_then", n1,
        [=](Index i, double& m) {
          // the upper half costs more: the thread with the lower half reaches the barrier first
          double w = 0;
          for (Index k = 0; k < (i >= n1 / 2 ? 200 : 0); ++k) w += std::sqrt(static_cast<double>(k + i));
          f[i] += 1 + (w < 0 ? 1 : 0);
          m = std::max(m, static_cast<double>(i));
        },
        n2,
        [=](Index e, double& m) {
          // count the first loop's finished items: all of them, whichever thread ran them
          Index done = 0;
          for (Index i = 0; i < n1; ++i) done += f[i] == run + 1;
          sn[e] = done;
          s[e] += 1;
          double w = 0;
          for (Index k = 0; k < (e % 5) * 2000; ++k) w += std::sqrt(static_cast<double>(k));  // uneven items
          m = std::max(m, n1 + static_cast<double>(e) + (w < 0 ? 1 : 0));
        },
        culm::backend::Max<double>(mx));
    CHECK(mx == static_cast<double>(n1 + n2 - 1));
    Index late = 0;
    for (Index e = 0; e < n2; ++e) late += seen[e] != n1;
    CHECK(late == 0);
  }
  Index wrong = 0;
  for (Index i = 0; i < n1; ++i) wrong += first[i] != 20;
  for (Index e = 0; e < n2; ++e) wrong += second[e] != 20;
  CHECK(wrong == 0);
}
