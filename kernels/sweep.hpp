#pragma once
/// \file sweep.hpp
/// Steps 3 to 7 of several time steps in one pass over the particles a step, a stretch of
/// them a thread (docs/architecture.md, the sweep): the pairs, the bonds and the final pass
/// of pairs.hpp, bonds.hpp and finish.hpp interleaved a chunk of sensor blocks at a time,
/// bitwise their results as three passes. The plan of the stretches is core's
/// (core/sweep_plan.hpp); this file runs it. Host execution spaces only.
#include <algorithm>
#include <atomic>

#include "backends/backend.hpp"
#include "kernels/bonds.hpp"
#include "kernels/dispatch.hpp"
#include "kernels/finish.hpp"
#include "kernels/pairs.hpp"

namespace culm::kernels {

/// Where a sweep stretch's ranges of pairs and bonds begin and end: at multiples of 8, so
/// that the batches of every width (1, 2, 4, 8 lanes) tile them and none straddles two
/// stretches.
constexpr Index kStretchAlign = 8;
/// The least pairs and bonds the sweep computes before it finishes the blocks they complete
/// (whole blocks: a chunk ends at the first block that reaches it).
constexpr Index kSweepChunk = 1024;
static_assert(kStretchAlign % math::kLanes == 0, "a stretch's ranges hold whole batches of the build's width");

/// sweep_steps' plan (culm::build_sweep_plan). Per sensor block: the pairs [0,
/// pair_end(blk)) and bonds [0, bond_end(blk)) cover every pair and bond that involves a
/// particle of blocks 0..blk, and no pair or bond after them involves a particle before the
/// block's end. The particles are cut into stretches, one a thread: stretch s sweeps the
/// blocks of its particles [stretch_at(s), stretch_at(s + 1)) and computes the pairs
/// [stretch_pair(s), stretch_pair(s + 1)) and bonds [stretch_bond(s), stretch_bond(s + 1))
/// (multiples of kStretchAlign). A block that a cut passes through, or that a pair or bond
/// of another stretch involves, is deferred: it is finished after every stretch is done
/// (deferred_blocks).
struct SweepPlan {
  Span<Index> pair_end;   ///< per sensor block: pair_off at the block's end (rows of first particles before it)
  Span<Index> bond_end;   ///< per sensor block: 1 + the last bond whose lower-numbered particle lies before its end
  Span<Index> stretch_at, stretch_pair, stretch_bond;   ///< stretches + 1 boundaries each (particles, pairs, bonds)
  /// per stretch: its inner pairs [inner_pair(2s), inner_pair(2s + 1)) and bonds likewise
  /// (multiples of kStretchAlign within its ranges), which involve no deferred particle;
  /// the rest of its ranges, before and after them, holds every one that does
  Span<Index> inner_pair, inner_bond;
  Span<unsigned char> deferred;   ///< per sensor block: 1 = finished after the stretches
  Span<Index> deferred_blocks;    ///< the deferred blocks, in order
  Span<int> broke;                ///< per stretch: whether a bond broke in the step (scratch)
  Span<double> value;             ///< per stretch: finish_step's value for its blocks in the step (scratch)
  Span<double> seconds;           ///< per stretch: its thread's time in the last call, waits left out (with 2 or more)
  Index stretches() const { return stretch_at.n - 1; }
};

/// Steps 3 to 7 of up to `steps` steps in one pass over the sensor blocks each, a stretch
/// of them a thread (backend::team_steps: one parallel region for all the steps, one
/// synchronisation a step). In a step each stretch first computes its outer pairs and bonds
/// (those outside its inner ranges, among them all that involve a deferred particle), then
/// its inner pairs and bonds, a chunk of blocks at a time (the pairs and bonds the chunk's
/// particles still wait for, then finish_step's work on each of its blocks that is not
/// deferred); then the deferred blocks are dealt to the threads as they come (all the outer
/// work is done by then, bar a late thread's). Each pair, bond and particle gets exactly the
/// arithmetic of compute_pair_contacts, compute_bonds and finish_step one after another, so
/// the results are bitwise theirs whatever the stretches (tests/test_determinism.cpp): a
/// pair or bond reads its particles before they move on (a stretch's inner ones before its
/// own blocks, the deferred ones before the deferred blocks), and a particle is finished
/// after every pair and bond that loads it. What the three passes read and write twice from
/// memory (the particles' state and the loads, 1 MB for tube12x100, about the L2) is read
/// once, a pair's or bond's loads are summed while still in the cache, and the threads wait
/// for each other once a step, at its end. Every step but the last takes
/// Finish::KickStart, the last `last`. After each step, one thread calls after(m, broke)
/// alone (m: finish_step's value for the step, broke: whether a bond broke in it); the steps
/// go on while it returns true. Returns the steps taken. Host execution spaces only (the
/// kernels are called on the arrays directly).
template <class Laws, class BondLaw, int W = math::kLanes, class After>
Index sweep_steps(const ParticleView& p, const PairView& c, const TableView& tab, const BondView& b, BondOptions opt,
                  const IncidenceView& inc, const GeomView& gv, Vec3 gravity, double dt, Scheme scheme, double vmax,
                  Span<Vec3> tip_ref, Span<Index> bad, const SweepPlan& plan, Index steps, Finish last,
                  const After& after) {
  const double vmax2 = vmax * vmax;
  // The three kernels' closures hold copies of the views (by value), which nothing writes
  // while the stretches run. Captured by reference, every thread read them through
  // pointers to the caller's locals (Simulation::step's, on the master thread's stack) and
  // reloaded them after each store the compiler could not tell apart from them; the other
  // thread then missed on those lines (perf, settle-dense at 2 threads in a build with a
  // thread team of culm's own: the hottest instruction, 7 % of the samples, was the load of
  // the table view's size). Copies: settle-fall at 2 threads 0.955 of the time, tube12x100
  // 0.983 (alternating).
  const auto pairs = [=](Index m0, Index m1) {
    if (m1 <= m0) return;
    dispatch<W>({false, c.capsules && has_object_copy<Laws>::value}, [&](auto on) {
      using On = decltype(on);
      if constexpr (On::isa == Isa::Avx512) culm_avx512_capsule_pair_range(&p, &c, &tab, dt, m0, m1);
      else
        with_laws_of<Laws>(tab.first_law, [&](auto laws) {
          using L = decltype(laws);
          if (c.capsules) compiled_for<On::isa>([&]() CULM_BODY { pair_range<L, On::lanes, true>(p, c, tab, dt, m0, m1); })();
          else compiled_for<On::isa>([&]() CULM_BODY { pair_range<L, On::lanes, false>(p, c, tab, dt, m0, m1); })();
        });
    });
  };
  const auto bonds = [=](Index m0, Index m1) -> int {
    if (m1 <= m0) return 0;
    return dispatch<W>({true, has_object_copy<BondLaw>::value && has_object_copy<Laws>::value}, [&](auto on) -> int {
      using On = decltype(on);
      if constexpr (On::isa == Isa::Avx512) return culm_avx512_bond_range(&p, &b, dt, &opt, m0, m1);
      else
        return with_bond_copy<Laws>(opt, [&](auto laws, auto alternatives) -> int {
          using L = decltype(laws);
          constexpr bool A = decltype(alternatives)::value;
          return compiled_for<On::isa>([&]() CULM_BODY { return bond_range<BondLaw, On::lanes, L, A>(p, b, dt, opt, m0, m1); })();
        });
    });
  };
  // the final pass's arguments for the steps before the last and for the last
  const FinishArgs fa_on{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax2, Finish::KickStart, tip_ref, bad};
  const FinishArgs fa_last{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax2, last, tip_ref, bad};
  const auto args_of = [&](Index n) -> const FinishArgs& { return n + 1 == steps ? fa_last : fa_on; };
  const auto finish = [](const FinishArgs& fa, Index blk, double& m) {
    dispatch<W>(finish_copies<Laws>(fa.c), [&](auto on) {
      using On = decltype(on);
      if constexpr (On::isa == Isa::Avx512) culm_avx512_finish_block(&fa, blk, &m);
      else compiled_for<On::isa>([&]() CULM_BODY { finish_block<Laws, On::lanes>(fa, blk, m); })();
    });
  };
  const Index ns = plan.stretches();
  const bool timed = ns > 1;
  if (timed)
    for (Index s = 0; s < ns; ++s) plan.seconds(s) = 0;
  const auto outer = [&](int s, Index /*n*/) {
    const double t0 = timed ? backend::wall_seconds() : 0.0;
    int brk = bonds(plan.stretch_bond(s), plan.inner_bond(2 * s));
    brk |= bonds(plan.inner_bond(2 * s + 1), plan.stretch_bond(s + 1));
    pairs(plan.stretch_pair(s), plan.inner_pair(2 * s));
    pairs(plan.inner_pair(2 * s + 1), plan.stretch_pair(s + 1));
    plan.broke(s) = brk;
    if (timed) plan.seconds(s) += backend::wall_seconds() - t0;
  };
  // a deferred block: its value joins the step's (a max: exact in any order)
  std::atomic<double> m_deferred_at{0.0};
  const auto deferred = [&](Index e, Index n) {
    const FinishArgs& fa = args_of(n);
    double m = 0;
    finish(fa, plan.deferred_blocks(e), m);
    for (double seen = m_deferred_at.load(std::memory_order_relaxed);
         m > seen && !m_deferred_at.compare_exchange_weak(seen, m, std::memory_order_relaxed);)
      ;
  };
  // stretch s's inner ranges and blocks, in order: each chunk of blocks after the inner
  // pairs and bonds it waits for
  const auto inner = [&](int s, Index n) {
    const double t0 = timed ? backend::wall_seconds() : 0.0;
    const FinishArgs& fa = args_of(n);
    const Index p0 = plan.inner_pair(2 * s), p1 = plan.inner_pair(2 * s + 1);
    const Index b0 = plan.inner_bond(2 * s), b1 = plan.inner_bond(2 * s + 1);
    Index pdone = p0, bdone = b0;
    int brk = 0;
    double m = 0;
    const Index blk_end = (plan.stretch_at(s + 1) + kSensorBlock - 1) / kSensorBlock;
    // a chunk of blocks at a time: its pairs and bonds, then its blocks' final passes (each
    // kernel's code stays in the instruction cache for kSweepChunk elements or more)
    for (Index blk = plan.stretch_at(s) / kSensorBlock; blk < blk_end;) {
      Index last_blk = blk;
      while (last_blk + 1 < blk_end &&
             plan.pair_end(last_blk) + plan.bond_end(last_blk) - pdone - bdone < kSweepChunk)
        ++last_blk;
      const Index pe = std::min(std::max(plan.pair_end(last_blk), p0), p1);
      const Index be = std::min(std::max(plan.bond_end(last_blk), b0), b1);
      if (pe > pdone) { pairs(pdone, pe); pdone = pe; }
      if (be > bdone) { brk |= bonds(bdone, be); bdone = be; }
      for (; blk <= last_blk; ++blk)
        if (!plan.deferred(blk)) finish(fa, blk, m);
    }
    pairs(pdone, p1);
    brk |= bonds(bdone, b1);
    plan.broke(s) |= brk;
    plan.value(s) = m;
    if (timed) plan.seconds(s) += backend::wall_seconds() - t0;
  };
  const auto go = [&](Index /*n*/) {
    double m = m_deferred_at.exchange(0.0, std::memory_order_relaxed);
    int brk = 0;
    for (Index s = 0; s < ns; ++s) {
      m = std::max(m, plan.value(s));
      brk |= plan.broke(s);
    }
    return after(m, brk != 0);
  };
  return backend::team_steps(static_cast<int>(ns), steps, outer, inner, plan.deferred_blocks.n, deferred, go);
}

}  // namespace culm::kernels
