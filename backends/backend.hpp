#pragma once
/// \file backend.hpp
/// The execution layer: Kokkos' verbs and meaning (parallel_for, parallel_reduce,
/// parallel_scan, fence, arrays with host mirrors) over three implementations:
/// serial loops, OpenMP loops, and a thin adapter over Kokkos. Kernels written against
/// this header compile unchanged on each. Nothing physical lives here.
#include <cstddef>
#include <cstdint>
#include <chrono>
#include <string>
#include <vector>
#include <algorithm>
#include <atomic>
#include <thread>
#include <exception>
#include <limits>

#include "culm/config.hpp"

#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
#include <Kokkos_Core.hpp>
#define CULM_INLINE KOKKOS_FORCEINLINE_FUNCTION
#define CULM_LAMBDA KOKKOS_LAMBDA
#if defined(__CUDA_ARCH__) || defined(__CUDACC__)
#define CULM_OUTLINE KOKKOS_FUNCTION __noinline__
#else
#define CULM_OUTLINE KOKKOS_FUNCTION __attribute__((noinline))
#endif
#else
// Kernels are small functions called from hot loops: always inline them.
#if defined(__GNUC__)
#define CULM_INLINE inline __attribute__((always_inline))
#define CULM_OUTLINE __attribute__((noinline))
#else
#define CULM_INLINE inline
#define CULM_OUTLINE
#endif
#define CULM_LAMBDA [=]
#endif
// A loop over a kernel's lanes unrolled whole, so that per-lane locals live in registers.
#if defined(__CUDACC__) || defined(__HIPCC__)
#define CULM_UNROLL_LANES _Pragma("unroll")
#elif defined(__GNUC__)
#define CULM_UNROLL_LANES _Pragma("GCC unroll 8")
#else
#define CULM_UNROLL_LANES
#endif
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP || defined(_OPENMP)
#include <omp.h>
#endif

namespace culm::backend {

using Index = std::int64_t;

/// Backend name as configured ("serial", "openmp", "kokkos").
inline const char* name() { return CULM_BACKEND_NAME; }

/// Threads the execution space uses for parallel_for.
inline int concurrency() {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  return omp_get_max_threads();
#elif CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  return Kokkos::DefaultExecutionSpace::concurrency();
#else
  return 1;
#endif
}

/// Whether the execution space runs on the host, in the calling thread when concurrency()
/// is 1 (the serial and OpenMP backends; Kokkos where its default space is a host one): a
/// kernel may then be called directly on the arrays, outside parallel_for.
inline bool host_execution() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  return Kokkos::SpaceAccessibility<Kokkos::HostSpace, Kokkos::DefaultExecutionSpace::memory_space>::accessible;
#else
  return true;
#endif
}

/// Seconds on a steady clock (for timing a thread's share of a loop).
inline double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// Set the thread count of the execution space (OpenMP only; others ignore it).
inline void set_threads(int n) {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  if (n > 0) omp_set_num_threads(n);
#else
  (void)n;
#endif
}

/// Initialises and finalises the execution space (Kokkos needs it; the others do nothing).
struct ScopeGuard {
  ScopeGuard(int& argc, char** argv) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    // Not argc/argv: Kokkos would take culm's own --threads for its option of that name.
    (void)argc; (void)argv;
    if (!Kokkos::is_initialized()) { Kokkos::initialize(); owner_ = true; }
#else
    (void)argc; (void)argv;
#endif
  }
  ~ScopeGuard() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    if (owner_) Kokkos::finalize();
#endif
  }
  ScopeGuard(const ScopeGuard&) = delete;
  ScopeGuard& operator=(const ScopeGuard&) = delete;
 private:
  bool owner_ = false;
};

inline void fence() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  Kokkos::fence();
#endif
}

/// Loops of less work than this (items x grain) run on the calling thread (OpenMP backend):
/// a parallel region costs a few microseconds and moves the loop's data between cores,
/// more than a loop of a few hundred particles or bonds takes (the 132-element bending
/// sample and the 11-ring tube run faster on one thread).
constexpr Index kParallelMin = 1024;

/// How one loop's index range is split among the host threads: contiguous stretches, one
/// per thread (each thread keeps the same data from step to step, unlike dynamic
/// scheduling), whose boundaries are refitted after every run of the loop to the time each
/// thread took, so that every thread finishes together. A stretch of costly items (the
/// touching pairs at the bottom of a bed) or a slower core then gets fewer items. Which
/// thread runs an item never changes what the item computes, so results do not depend on
/// the split. Used by the OpenMP backend; serial runs and Kokkos ignore it. One per loop
/// of a simulation; not shared between loops that run at the same time.
class Balance {
 public:
  static constexpr int kMaxThreads = 64;
  /// Share of the range of thread k (of the threads of the last split), for reports.
  double share(int k) const { return k < p_ ? cut_[k + 1] - cut_[k] : 0.0; }
  int threads() const { return p_; }
  /// Make the split one for p threads (even when it is new or was for another count).
  void prepare(int p) {
    if (p == p_ || p < 1 || p > kMaxThreads) return;
    p_ = p;
    for (int k = 0; k <= p; ++k) cut_[k] = static_cast<double>(k) / p;
  }
  /// Thread k's items [b, e) of n (adjacent threads meet: no gap, no overlap).
  void range(int k, Index n, Index& b, Index& e) const { b = at(k, n); e = at(k + 1, n); }
  void record(int k, double seconds) { t_[k] = seconds; }
  /// Move the boundaries towards equal times: the time of a stretch taken as spread evenly
  /// over it, each boundary moved half of the way to where the times would be equal, by at
  /// most 1 % of the range a run (a thread descheduled for a moment moves it little).
  void refit() {
    const int p = p_;
    if (p < 2) return;
    double total = 0;
    for (int k = 0; k < p; ++k) {
      if (!(t_[k] > 0)) return;
      total += t_[k];
    }
    double next[kMaxThreads + 1];
    next[0] = 0;
    next[p] = 1;
    int seg = 0;
    double before = 0;   // time of the stretches before seg
    for (int m = 1; m < p; ++m) {
      const double goal = total * m / p;
      while (seg < p - 1 && before + t_[seg] < goal) before += t_[seg++];
      const double width = cut_[seg + 1] - cut_[seg];
      const double where = cut_[seg] + width * std::min(1.0, (goal - before) / t_[seg]);
      const double move = std::clamp(0.5 * (where - cut_[m]), -0.01, 0.01);
      next[m] = cut_[m] + move;
    }
    // every thread keeps at least a tenth of an even share
    const double least = 0.1 / p;
    for (int m = 1; m < p; ++m) next[m] = std::max(next[m], next[m - 1] + least);
    for (int m = p - 1; m >= 1; --m) next[m] = std::min(next[m], next[m + 1] - least);
    for (int m = 1; m < p; ++m) cut_[m] = next[m];
  }

 private:
  Index at(int k, Index n) const {
    if (k >= p_) return n;
    return std::min(n, static_cast<Index>(cut_[k] * static_cast<double>(n) + 0.5));
  }
  int p_ = 0;
  double cut_[kMaxThreads + 1] = {0};
  double t_[kMaxThreads] = {0};
};

namespace detail {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
/// Runs body(b, e) on each thread of a parallel region over its stretch of [0, n) from
/// bal (timed, then bal refitted), or over the static split without one.
template <class Body>
void balanced_region(Index n, Balance* bal, const Body& body) {
  if (bal) bal->prepare(omp_get_max_threads());
  bool timed = false;   // the team had the split's thread count: every thread recorded a time
#pragma omp parallel
  {
    const int nt = omp_get_num_threads(), k = omp_get_thread_num();
    if (k == 0) timed = bal && nt == bal->threads();
    if (bal && nt == bal->threads()) {
      Index b, e;
      bal->range(k, n, b, e);
      const double t0 = omp_get_wtime();
      body(b, e);
      bal->record(k, omp_get_wtime() - t0);
    } else {
      const Index chunk = n / nt, extra = n % nt;
      const Index b = k * chunk + std::min<Index>(k, extra);
      body(b, b + chunk + (k < extra ? 1 : 0));
    }
  }
  if (timed && bal) bal->refit();   // (bal tested again: GCC cannot tell timed implies it)
}
#endif
}  // namespace detail

/// parallel_for(label, n, f): f(i) for i in [0, n). grain: the work of one item in units
/// of a simple per-element item (a block of 512 particles has grain 512), for the OpenMP
/// decision whether a loop is worth a fork. bal: the loop's split among threads (Balance;
/// null: an even split).
template <class F>
void parallel_for(const char* label, Index n, const F& f, Index grain = 1, Balance* bal = nullptr) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  (void)grain; (void)bal;
  Kokkos::parallel_for(label, Kokkos::RangePolicy<Kokkos::IndexType<Index>>(0, n), f);
#elif CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  (void)label;
  // Small loops (a single bending sample) cost more to fork than to run; decided here,
  // since even a parallel region with if(false) calls into the runtime.
  if (n * grain < kParallelMin) {
    for (Index i = 0; i < n; ++i) f(i);
    return;
  }
  detail::balanced_region(n, bal, [&](Index b, Index e) {
    for (Index i = b; i < e; ++i) f(i);
  });
#else
  (void)label; (void)grain; (void)bal;
  for (Index i = 0; i < n; ++i) f(i);
#endif
}

/// Host work on host data (not the execution space's arrays): f(c) for c in [0, n), the host
/// threads taking one item at a time as they come (OpenMP backend; elsewhere in order). For
/// set-up loops whose items differ in cost, such as a neighbour build's chunks of rows; one
/// item runs on the calling thread (no fork for nothing).
template <class F>
void host_dynamic_for(Index n, const F& f) {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
#pragma omp parallel for schedule(dynamic, 1) if (n >= 2)
  for (Index c = 0; c < n; ++c) f(c);
#else
  for (Index c = 0; c < n; ++c) f(c);
#endif
}

/// Two pieces of host work side by side where `parallel` (two host threads, OpenMP backend),
/// else a() then b(). An exception of either is thrown after both have ended.
template <class A, class B>
void host_both(bool parallel, const A& a, const B& b) {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  if (parallel) {
    // an exception may not leave a section: each part's is kept and thrown after both
    std::exception_ptr failed[2];
#pragma omp parallel sections num_threads(2)
    {
#pragma omp section
      try { a(); } catch (...) { failed[0] = std::current_exception(); }
#pragma omp section
      try { b(); } catch (...) { failed[1] = std::current_exception(); }
    }
    for (const std::exception_ptr& e : failed)
      if (e) std::rethrow_exception(e);
    return;
  }
#else
  (void)parallel;
#endif
  a();
  b();
}

/// Reducer tags with Kokkos' names. Max and min are exact in any order; Sum of
/// floating-point values is not: use deterministic_sum where results must not depend
/// on the thread count.
template <class T> struct Max { T& ref; explicit Max(T& r) : ref(r) {} };
template <class T> struct Min { T& ref; explicit Min(T& r) : ref(r) {} };
template <class T> struct Sum { T& ref; explicit Sum(T& r) : ref(r) {} };

namespace detail {
template <class T> struct MaxOp { static T init() { return std::numeric_limits<T>::lowest(); } static void join(T& a, const T& b) { if (b > a) a = b; } };
template <class T> struct MinOp { static T init() { return std::numeric_limits<T>::max(); } static void join(T& a, const T& b) { if (b < a) a = b; } };
template <class T> struct SumOp { static T init() { return T(0); } static void join(T& a, const T& b) { a += b; } };

template <class Op, class T, class F>
void native_reduce(Index n, const F& f, T& result, Index grain, Balance* bal) {
  T total = Op::init();
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  if (n * grain < kParallelMin) {
    for (Index i = 0; i < n; ++i) f(i, total);
    result = total;
    return;
  }
  balanced_region(n, bal, [&](Index b, Index e) {
    T local = Op::init();
    for (Index i = b; i < e; ++i) f(i, local);
#pragma omp critical(culm_reduce)
    Op::join(total, local);
  });
#else
  (void)grain; (void)bal;
  for (Index i = 0; i < n; ++i) f(i, total);
#endif
  result = total;
}
/// A pause in a spin loop (x86: the pause instruction).
inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}
}  // namespace detail

/// Spins of team_steps' waits before they yield the CPU (about 20 us of pauses, as
/// culm's GOMP_SPINCOUNT).
constexpr int kBarrierSpins = 1000;

namespace detail {
/// Waits until counter reaches at least v: spins, then yields the CPU (as the passive wait
/// policy would, for a thread held up elsewhere). libgomp's barrier makes a futex wake (a
/// system call, about 1 us on this kind of VM) every time, with or without a waiting thread.
inline void wait_at_least(const std::atomic<Index>& counter, Index v) {
  for (int spin = 0; counter.load(std::memory_order_acquire) < v; ++spin) {
    if (spin < kBarrierSpins) cpu_relax();
    else std::this_thread::yield();
  }
}
}  // namespace detail

/// Steps of a team of `parts` workers, up to `steps` of them: in step n, every part s runs
/// first(s, n), then second(s, n); the m items mid(i, n), i in [0, m), are dealt one at a
/// time to whichever thread asks next once it is done with its parts' second, each after
/// every part's first of the step (a thread that finishes first takes more: the step's
/// uneven costs even out); once all of the step is done, the last thread calls go(n)
/// alone, and the team takes step n + 1 if go returned true. Returns the steps taken. So
/// a step's second(s, n) may overlap other parts' first and second and the mid items, and
/// nothing of step n + 1 begins before all of step n is done: one synchronisation a step,
/// where a loop a step would make two (the fork and the join) and a barrier a third.
/// OpenMP: one parallel region for all the steps, a thread a part, at most as many as the
/// threads (a smaller team takes several parts in turn; one thread: as the other
/// backends); the other backends: first, then second, of every part, the mid items and go,
/// in order on the calling thread. mid and go must not throw. Host execution spaces (the
/// functors are called with host data).
template <class F1, class F2, class FM, class FG>
Index team_steps(int parts, Index steps, const F1& first, const F2& second, Index m, const FM& mid, const FG& go) {
  if (steps <= 0 || parts <= 0) return 0;
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  const int team = std::min(parts, omp_get_max_threads());
  if (team > 1) {
    std::atomic<Index> firsts{0}, dealt{0}, ends{0}, released{0};
    std::atomic<bool> more{true};
    Index taken = 0;
#pragma omp parallel num_threads(team)
    {
      const int nt = omp_get_num_threads(), k = omp_get_thread_num();
      for (Index n = 0;; ++n) {
        for (int s = k; s < parts; s += nt) {
          first(s, n);
          firsts.fetch_add(1, std::memory_order_acq_rel);
        }
        for (int s = k; s < parts; s += nt) second(s, n);
        if (m > 0) {
          detail::wait_at_least(firsts, (n + 1) * parts);
          for (Index i = dealt.fetch_add(1, std::memory_order_relaxed); i < m; i = dealt.fetch_add(1, std::memory_order_relaxed))
            mid(i, n);
        }
        if (ends.fetch_add(1, std::memory_order_acq_rel) + 1 == (n + 1) * nt) {
          const bool on = go(n) && n + 1 < steps;
          if (!on) taken = n + 1;
          dealt.store(0, std::memory_order_relaxed);
          more.store(on, std::memory_order_relaxed);
          released.store(n + 1, std::memory_order_release);
        } else {
          detail::wait_at_least(released, n + 1);
        }
        if (!more.load(std::memory_order_relaxed)) break;
      }
    }
    return taken;
  }
#endif
  for (Index n = 0; n < steps; ++n) {
    for (int s = 0; s < parts; ++s) first(s, n);
    for (int s = 0; s < parts; ++s) second(s, n);
    for (Index i = 0; i < m; ++i) mid(i, n);
    if (!go(n)) return n + 1;
  }
  return steps;
}

/// parallel_reduce(label, n, f, Max<T>(r)): f(i, acc) updates acc. grain, bal: as parallel_for.
template <class F, class T>
void parallel_reduce(const char* label, Index n, const F& f, Max<T> r, Index grain = 1,
                     Balance* bal = nullptr) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  (void)grain; (void)bal;
  Kokkos::parallel_reduce(label, Kokkos::RangePolicy<Kokkos::IndexType<Index>>(0, n), f, Kokkos::Max<T>(r.ref));
#else
  (void)label; detail::native_reduce<detail::MaxOp<T>>(n, f, r.ref, grain, bal);
#endif
}
template <class F, class T>
void parallel_reduce(const char* label, Index n, const F& f, Min<T> r, Index grain = 1,
                     Balance* bal = nullptr) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  (void)grain; (void)bal;
  Kokkos::parallel_reduce(label, Kokkos::RangePolicy<Kokkos::IndexType<Index>>(0, n), f, Kokkos::Min<T>(r.ref));
#else
  (void)label; detail::native_reduce<detail::MinOp<T>>(n, f, r.ref, grain, bal);
#endif
}
template <class F, class T>
void parallel_reduce(const char* label, Index n, const F& f, Sum<T> r, Index grain = 1,
                     Balance* bal = nullptr) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  (void)grain; (void)bal;
  Kokkos::parallel_reduce(label, Kokkos::RangePolicy<Kokkos::IndexType<Index>>(0, n), f, Kokkos::Sum<T>(r.ref));
#else
  (void)label; detail::native_reduce<detail::SumOp<T>>(n, f, r.ref, grain, bal);
#endif
}

/// parallel_scan(label, n, f): f(i, update, final) as in Kokkos (exclusive prefix in
/// `update` when final is true). Integer scans only need this to be exact.
template <class F, class T>
void parallel_scan(const char* label, Index n, const F& f, T& total) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  Kokkos::parallel_scan(label, Kokkos::RangePolicy<Kokkos::IndexType<Index>>(0, n), f, total);
#else
  (void)label;
  // The scans here are over counts (cheap next to the work they index): serial is exact
  // and leaves no thread-count dependence.
  T acc = T(0);
  for (Index i = 0; i < n; ++i) f(i, acc, true);
  total = acc;
#endif
}

/// Sum of f(i) over [0, n) whose rounding does not depend on the thread count: fixed
/// blocks of 512 summed in parallel, then the block sums in order.
template <class T, class F>
T deterministic_sum(const char* label, Index n, const F& f) {
  constexpr Index block = 512;
  const Index nb = (n + block - 1) / block;
  std::vector<T> partial(static_cast<std::size_t>(nb), T(0));
  T* p = partial.data();
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  // host-side reduction over host-accessible data
  (void)label;
  for (Index b = 0; b < nb; ++b) {
#else
  (void)label;
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
#pragma omp parallel for schedule(static) if (nb >= 8)
#endif
  for (Index b = 0; b < nb; ++b) {
#endif
    T s = T(0);
    const Index e = std::min(n, (b + 1) * block);
    for (Index i = b * block; i < e; ++i) s += f(i);
    p[b] = s;
  }
  T total = T(0);
  for (Index b = 0; b < nb; ++b) total += p[b];
  return total;
}

/// A light, trivially copyable handle to an array in the execution space: what kernels
/// capture. (i) access; no ownership.
template <class T>
struct Span {
  T* ptr = nullptr;
  Index n = 0;
  CULM_INLINE T& operator()(Index i) const { return ptr[i]; }
  CULM_INLINE Index size() const { return n; }
};

/// An owning array in the execution space with a host mirror. On host-memory backends
/// (serial, openmp, Kokkos Serial/OpenMP) the mirror is the same memory and the syncs do
/// nothing; on a device Kokkos build they copy.
template <class T>
class Array {
 public:
  Array() = default;
  explicit Array(Index n) { resize(n); }
  void resize(Index n) {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    if (view_.extent(0) == static_cast<std::size_t>(n)) return;
    Kokkos::resize(view_, static_cast<std::size_t>(n));
    mirror_ = Kokkos::create_mirror_view(view_);
#else
    data_.resize(static_cast<std::size_t>(n));
#endif
  }
  Index size() const {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    return static_cast<Index>(view_.extent(0));
#else
    return static_cast<Index>(data_.size());
#endif
  }
  /// Execution-space handle.
  Span<T> span() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    return Span<T>{view_.data(), size()};
#else
    return Span<T>{data_.data(), size()};
#endif
  }
  Span<const T> span() const {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    return Span<const T>{view_.data(), size()};
#else
    return Span<const T>{data_.data(), size()};
#endif
  }
  /// Host mirror (valid after to_host on device builds).
  T* host() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    return mirror_.data();
#else
    return data_.data();
#endif
  }
  const T* host() const {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    return mirror_.data();
#else
    return data_.data();
#endif
  }
  T& operator[](Index i) { return host()[i]; }
  const T& operator[](Index i) const { return host()[i]; }
  void to_host() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    Kokkos::deep_copy(mirror_, view_);
#endif
  }
  void to_device() {
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
    Kokkos::deep_copy(view_, mirror_);
#endif
  }
  void fill(const T& v) { std::fill(host(), host() + size(), v); to_device(); }
  void assign(const std::vector<T>& v) {
    resize(static_cast<Index>(v.size()));
    std::copy(v.begin(), v.end(), host());
    to_device();
  }
  std::vector<T> to_vector() {
    to_host();
    return std::vector<T>(host(), host() + size());
  }
  std::size_t bytes() const { return static_cast<std::size_t>(size()) * sizeof(T); }

 private:
#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
  Kokkos::View<T*> view_{"culm::Array", 0};
  typename Kokkos::View<T*>::HostMirror mirror_ = Kokkos::create_mirror_view(view_);
#else
  std::vector<T> data_;
#endif
};

}  // namespace culm::backend
