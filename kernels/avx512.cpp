/// \file avx512.cpp
/// Three kernels of kernels/ compiled for AVX-512 in 8 lanes for the registered laws
/// (kernels/laws/registry.hpp), which a build for the default x86-64 target takes at run
/// time where the CPU has AVX-512 F, VL and DQ (kernels/dispatch.hpp, backends/pack.hpp:
/// DispatchPath::Avx512): the bond update (bonds.hpp), the capsule pair loop (pairs.hpp)
/// and, for capsules, the final pass over the particles (finish.hpp: the gather, the walls,
/// the kicks and the next step's start, whose Richardson rotation is most of it).
/// This file alone is compiled with -mavx2 -mavx512f -mavx512vl -mavx512dq and, like every
/// file, -ffp-contract=off: each lane computes what the scalar code does, bit for bit (the
/// kernels' width tests compare every path).
///
/// Every inline function and template instantiated here would otherwise be a weak symbol
/// shared with the files compiled for the default target, and the linker would keep one
/// copy of each, perhaps this file's, which a CPU without AVX-512 cannot run. So culm's
/// headers are read here with the namespace culm renamed: nothing of culm in this object
/// shares a name with the rest. The five entries below are its only external names (the
/// test avx512_object_symbols lists the object's symbols and fails on any other): the two
/// kernels over all bonds or pairs, over a range of them in the calling thread
/// (sweep_steps), and the final pass over one block of particles.
#if !(defined(__AVX512F__) && defined(__AVX512VL__) && defined(__AVX512DQ__))
#error "kernels/avx512.cpp is compiled with -mavx2 -mavx512f -mavx512vl -mavx512dq"
#endif

#define culm culm_avx512
#include "kernels/step.hpp"
#undef culm

namespace K = culm_avx512::kernels;
using Balance = culm_avx512::backend::Balance;
static_assert(culm_avx512::math::kLanes == 8, "8 lanes of AVX-512");

template <class T> static const T& as(const void* p) { return *static_cast<const T*>(p); }

extern "C" int culm_avx512_bonds(const void* p, const void* b, double dt, const void* opt, void* bal) {
  return K::bond_loop<K::BondV2Law, K::ContactLaws, 8>(as<K::ParticleView>(p), as<K::BondView>(b), dt,
                                                        as<K::BondOptions>(opt), static_cast<Balance*>(bal))
             ? 1
             : 0;
}

extern "C" void culm_avx512_capsule_pairs(const void* p, const void* c, const void* tab, double dt, void* bal) {
  K::pair_loop<K::ContactLaws, 8, true>(as<K::ParticleView>(p), as<K::PairView>(c), as<K::TableView>(tab), dt,
                                        static_cast<Balance*>(bal));
}

extern "C" int culm_avx512_bond_range(const void* p, const void* b, double dt, const void* opt, long m0, long m1) {
  const K::BondOptions& o = as<K::BondOptions>(opt);
  return K::with_bond_copy<K::ContactLaws>(o, [&](auto laws, auto alternatives) -> int {
    return K::bond_range<K::BondV2Law, 8, decltype(laws), decltype(alternatives)::value>(
        as<K::ParticleView>(p), as<K::BondView>(b), dt, o, m0, m1);
  });
}

extern "C" void culm_avx512_capsule_pair_range(const void* p, const void* c, const void* tab, double dt, long m0,
                                               long m1) {
  const K::TableView& t = as<K::TableView>(tab);
  K::with_laws_of<K::ContactLaws>(t.first_law, [&](auto laws) {
    K::pair_range<decltype(laws), 8, true>(as<K::ParticleView>(p), as<K::PairView>(c), t, dt, m0, m1);
  });
}

extern "C" void culm_avx512_finish_block(const void* args, long blk, double* m) {
  K::finish_block<K::ContactLaws, 8>(as<K::FinishArgs>(args), blk, *m);
}
