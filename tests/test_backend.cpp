// The execution layer's load balance (backend::Balance): a loop's split among the threads
// moves towards equal thread times, for items of uneven cost and threads of unequal speed,
// and every split covers each item exactly once.
#include <catch2/catch.hpp>

#include <atomic>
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

TEST_CASE("team_steps: each part's first and second once a step, each mid item once after every first of its "
          "step, go after all of the step and before any of the next, and a step's go returning false the last step",
          "[backend]") {
  // The sweep's steps: the stretches' outer elements (first) and inner ones (second), the
  // deferred blocks (the mid items), the checks between steps (go). Counters are atomics: a
  // check reads what other threads write, and must see it where team_steps orders it, not
  // by chance.
  constexpr Index kSteps = 200, kItems = 7;
  for (int parts : {1, 2, 3, 5})
    for (Index stop : {Index(-1), Index(150)}) {
      std::vector<std::atomic<int>> first(static_cast<std::size_t>(parts * kSteps)), second(first.size());
      std::vector<std::atomic<int>> mid(static_cast<std::size_t>(kItems * kSteps)), go(static_cast<std::size_t>(kSteps));
      for (auto* v : {&first, &second, &mid, &go})
        for (auto& x : *v) x.store(0);
      std::atomic<int> wrong{0};
      const auto at = [parts](int s, Index n) { return static_cast<std::size_t>(n * parts + s); };
      const auto item = [](Index i, Index n) { return static_cast<std::size_t>(n * kItems + i); };
      const auto busy = [](int k) {
        double w = 0;
        for (int i = 0; i < k; ++i) w += std::sqrt(static_cast<double>(i));
        return w < 0;
      };
      const auto all_parts = [&](const std::vector<std::atomic<int>>& v, Index n) {
        for (int s = 0; s < parts; ++s)
          if (v[at(s, n)].load() != 1) return false;
        return true;
      };
      const auto all_items = [&](Index n) {
        for (Index i = 0; i < kItems; ++i)
          if (mid[item(i, n)].load() != 1) return false;
        return true;
      };
      const Index taken = culm::backend::team_steps(
          parts, kSteps,
          [&](int s, Index n) {
            // the step before is done, its mid items and go included
            if (n > 0 && (go[n - 1].load() != 1 || !all_parts(second, n - 1) || !all_items(n - 1))) ++wrong;
            first[at(s, n)] += 1 + busy(s == 1 ? 3000 : 10);   // part 1's first is slow
          },
          [&](int s, Index n) {
            if (first[at(s, n)].load() != 1 || (n > 0 && go[n - 1].load() != 1)) ++wrong;
            second[at(s, n)] += 1 + busy(s == 0 ? 3000 : 10);   // part 0's second is slow
          },
          kItems,
          [&](Index i, Index n) {
            if (!all_parts(first, n) || mid[item(i, n)].load() != 0) ++wrong;
            mid[item(i, n)] += 1 + busy(static_cast<int>(i) * 500);   // uneven items
          },
          [&](Index n) {
            if (!all_parts(second, n) || !all_items(n)) ++wrong;
            // nothing of the next step has begun
            if (n + 1 < kSteps)
              for (int s = 0; s < parts; ++s)
                if (first[at(s, n + 1)].load() != 0) ++wrong;
            go[n] += 1;
            return n != stop;
          });
      INFO(parts << " part(s), " << (stop < 0 ? "no stop" : "go false after step 150"));
      const Index want = stop < 0 ? kSteps : stop + 1;
      CHECK(taken == want);
      CHECK(wrong.load() == 0);
      // each call once for the steps taken, none for the others
      Index miscount = 0;
      for (Index n = 0; n < kSteps; ++n) {
        const int once = n < want ? 1 : 0;
        miscount += go[n].load() != once;
        for (Index i = 0; i < kItems; ++i) miscount += mid[item(i, n)].load() != once;
        for (int s = 0; s < parts; ++s) miscount += (first[at(s, n)].load() != once) + (second[at(s, n)].load() != once);
      }
      CHECK(miscount == 0);
    }
}
